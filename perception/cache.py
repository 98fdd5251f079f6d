"""Where the stack keeps what it derives from its inputs: ``$XDG_CACHE_HOME/mooring`` (``~/.cache/mooring``).

Never inside the package tree. Each kind of artefact has its own folder below :func:`cache_root`:
``numba/`` (the compiled kernels, :mod:`perception._kernels`), ``artefacts/<kind>/<key>.npz`` (the arrays
:func:`cached_arrays` keeps: the scaled, measured bollard model and the templates' lookup tables) and
``bench/<sha>/`` (old commits extracted by ``perception.bench --against``).

An artefact's key is the SHA-256 of everything it is made from: the content of its input files (not
their names or dates), the configuration values that shape it, the source text of the code that builds
it and :data:`CACHE_FORMAT`. A changed input is a new key, so a stale entry is never found. An entry
holds its key and the SHA-256 of its arrays' bytes; one whose key or digest does not match, or that
does not load (truncated, garbled, not an ``.npz``), is rebuilt and replaced, never used. Entries are
written to a temporary file and renamed, so a reader sees a whole entry or none. Writing an entry removes
the entries of its kind that were neither read nor written for :data:`UNUSED_DAYS` days (each edit of the
code that builds an artefact is a new key, and the old entries would otherwise stay). ``MOORING_CACHE=off``
builds everything afresh and writes nothing; ``rm -rf ~/.cache/mooring/artefacts`` clears the cache.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import time
import zipfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

CACHE_FORMAT = 1  # bump when the entry layout changes
DISABLE_ENV = "MOORING_CACHE"  # "off": no artefact cache (build everything, write nothing)
MAX_ENTRY_BYTES = 256 * 1024 * 1024  # an entry larger than this is not read (and rebuilt) [bytes]
UNUSED_DAYS = 30  # an entry neither read nor written for this long is removed when its kind is written [days]
PART_HOURS = 1  # a writer's temporary file older than this was left by a killed writer: removed [hours]


def cache_root() -> Path:
    """``$XDG_CACHE_HOME/mooring``, or ``~/.cache/mooring`` when ``XDG_CACHE_HOME`` is unset or empty."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "mooring"


def artefact_dir(kind: str) -> Path:
    """The folder of one kind of artefact: ``cache_root()/artefacts/<kind>``."""
    return cache_root() / "artefacts" / kind


def enabled() -> bool:
    """Whether the artefact cache is used (``MOORING_CACHE`` is not ``off``/``0``/``no``)."""
    return os.environ.get(DISABLE_ENV, "").strip().lower() not in ("off", "0", "no", "false")


def file_digest(path: str | Path) -> str:
    """SHA-256 of a file's content (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def source_digest(modules: Iterable[str | Path]) -> str:
    """SHA-256 of the source files' text: the code that builds an artefact is part of its key."""
    h = hashlib.sha256()
    for path in modules:
        h.update(Path(path).read_bytes())
    return h.hexdigest()


def array_digest(arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 over the arrays' names, dtypes, shapes and bytes (in name order)."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def artefact_key(kind: str, parts: dict[str, Any]) -> str:
    """The key of an artefact of ``kind`` made from ``parts`` (JSON-able: digests, numbers, strings)."""
    text = json.dumps({"kind": kind, "format": CACHE_FORMAT, **parts}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _read_entry(path: Path, key: str) -> dict[str, np.ndarray] | None:
    """The entry's arrays when it is whole and is the entry of ``key``; None otherwise (never raises)."""
    try:
        if not path.is_file() or path.stat().st_size > MAX_ENTRY_BYTES:
            return None
        with np.load(path, allow_pickle=False) as z:
            arrays = {name: z[name] for name in z.files}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zipfile.LargeZipFile):
        return None
    meta = arrays.pop("__key__", None), arrays.pop("__digest__", None)
    if meta[0] is None or meta[1] is None or str(meta[0]) != key or str(meta[1]) != array_digest(arrays):
        return None
    return arrays


def _write_entry(path: Path, key: str, arrays: dict[str, np.ndarray]) -> None:
    """Write an entry atomically; a cache that cannot be written is skipped (the result stands)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem[:16]}.", suffix=".part")
        try:
            payload: dict[str, Any] = {"__key__": np.array(key), "__digest__": np.array(array_digest(arrays)), **arrays}
            with os.fdopen(fd, "wb") as fh:
                np.savez(fh, **payload)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError:
        pass


def _touch(path: Path) -> None:
    """Mark an entry as used now (its modification time), so :func:`_prune` keeps it."""
    try:
        os.utime(path)
    except OSError:
        pass


def _prune(folder: Path, now_s: float | None = None) -> list[Path]:
    """Remove the entries of one kind unused for :data:`UNUSED_DAYS` (another input's, another version of
    the code's: never found again) and writers' temporary files older than :data:`PART_HOURS`; returns
    what was removed. A removed entry that is wanted again is rebuilt."""
    now = time.time() if now_s is None else now_s
    removed = []
    for path, max_age_s in (
        *((q, UNUSED_DAYS * 86400.0) for q in folder.glob("*.npz")),
        *((q, PART_HOURS * 3600.0) for q in folder.glob(".*.part")),
    ):
        try:
            if now - path.stat().st_mtime > max_age_s:
                path.unlink()
                removed.append(path)
        except OSError:
            continue
    return removed


def cached_arrays(
    kind: str,
    parts: dict[str, Any],
    build: Callable[[], dict[str, np.ndarray]],
    valid: Callable[[dict[str, np.ndarray]], bool] | None = None,
) -> tuple[dict[str, np.ndarray], bool]:
    """``(arrays, hit)``: the entry of ``kind`` keyed by ``parts`` if a valid one is cached, else ``build()``
    (stored for next time). ``hit`` says which. An invalid entry (another key, a wrong digest, unreadable,
    missing arrays, or one that ``valid`` refuses: shapes, index ranges) is rebuilt and overwritten."""
    if not enabled():
        return build(), False
    key = artefact_key(kind, parts)
    path = artefact_dir(kind) / f"{key}.npz"
    found = _read_entry(path, key)
    if found is not None:
        try:
            ok = valid is None or bool(valid(found))
        except (KeyError, ValueError, TypeError, IndexError):
            ok = False
        if ok:
            _touch(path)
            return found, True
    arrays = {name: np.asarray(value) for name, value in build().items()}
    _write_entry(path, key, arrays)
    _prune(path.parent)
    return arrays, False
