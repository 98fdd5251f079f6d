"""Where the bundled ``config/`` and ``data/`` are: the checkout's folders, or the installed package's.

Run from a checkout, the repository root holds ``config/`` and ``data/`` (the README's layout). Installed
by ``pip install .``, the same folders are the packages ``mooring_stack_config`` and
``mooring_stack_data`` (``package-dir`` in ``pyproject.toml`` maps them onto the two folders), found with
:mod:`importlib.resources`. A relative path in a configuration file resolves against that root: its
first part ``config`` or ``data`` names the bundled folder.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

BUNDLED = {"config": "mooring_stack_config", "data": "mooring_stack_data"}  # folder -> installed package
DEFAULT_SITE = "config/mooring.toml"


def checkout_root() -> Path | None:
    """The repository root when running from a checkout (it holds ``pyproject.toml``, ``config/``, ``data/``)."""
    root = Path(__file__).resolve().parents[1]
    if (root / "pyproject.toml").is_file() and (root / "config").is_dir() and (root / "data").is_dir():
        return root
    return None


def bundled_folder(name: str) -> Path:
    """The bundled folder ``name`` (``"config"`` or ``"data"``): the checkout's, else the installed package's."""
    root = checkout_root()
    if root is not None:
        return root / name
    files = importlib.resources.files(BUNDLED[name])
    return Path(str(files))


def resolve(value: str | Path) -> Path:
    """A configured path: absolute as given; relative against the project root (``data/...`` and
    ``config/...`` are the bundled folders; anything else is relative to the checkout, or to the current
    folder when installed)."""
    path = Path(value)
    if path.is_absolute():
        return path
    root = checkout_root()
    if root is not None:
        return root / path
    if path.parts and path.parts[0] in BUNDLED:
        return bundled_folder(path.parts[0]).joinpath(*path.parts[1:])
    return Path.cwd() / path


def default_site_config() -> Path:
    """The bundled site configuration ``config/mooring.toml``."""
    return resolve(DEFAULT_SITE)
