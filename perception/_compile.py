"""How the per-frame kernels run: compiled ahead of time, or just in time by numba.

The kernels (:mod:`perception._kernels`, :mod:`perception.thin`) are plain Python functions decorated with
:func:`kernel`. ``python -m perception.aot`` (``make setup`` runs it) compiles them ahead of time into one
extension module in the artefact cache (``$XDG_CACHE_HOME/mooring/aot/<key>/``), the key the digest of the
kernels' source, the Python and numpy versions and the machine; :func:`kernel` then hands out the module's
functions, and a one-shot run never imports numba (its import, typing set-up and cache loads were three
quarters of ``mooring.plan``'s set-up). Without the module, or with ``MOORING_KERNELS=jit``, every kernel is
compiled by numba on first use (cached on disk by numba, as before). An entry that cannot be loaded is
removed and numba used: a cache entry is rebuilt, never trusted.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import platform
import shutil
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

from perception.cache import cache_root

MODULE = "mooring_kernels"
SOURCES = ("_kernels.py", "thin.py", "_compile.py", "aot.py")  # what the compiled module is made from
_HERE = Path(__file__).resolve().parent


def mode() -> str:
    """``MOORING_KERNELS``: ``auto`` (the ahead-of-time module when it is built, the default) or ``jit``."""
    value = os.environ.get("MOORING_KERNELS", "auto").strip().lower() or "auto"
    if value not in ("auto", "jit"):  # read at import, before any command line can catch it: one line, exit 2
        print(f"error: MOORING_KERNELS must be 'auto' or 'jit', not {value!r}", file=sys.stderr)
        raise SystemExit(2)
    return value


def _cpu() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if line.startswith(("model name", "flags")):
                    return line.strip()
    except OSError:
        pass
    return platform.processor()


def aot_key() -> str:
    """The digest naming the compiled module: the kernels' source, Python, numpy and the machine's CPU."""
    import numpy as np

    h = hashlib.sha256()
    for name in SOURCES:
        h.update((_HERE / name).read_bytes())
    for part in (sys.version, np.__version__, platform.machine(), _cpu()):
        h.update(part.encode())
    return h.hexdigest()[:24]


def aot_folder() -> Path:
    """Where the compiled module of this source lives (whether or not it is built)."""
    return cache_root() / "aot" / aot_key()


def _find(folder: Path) -> Path | None:
    found = sorted(folder.glob(f"{MODULE}*.so")) + sorted(folder.glob(f"{MODULE}*.pyd"))
    return found[0] if found else None


_loaded: dict[str, ModuleType | None] = {}
_guarded: dict[str, Callable[..., Any]] = {}
MANIFEST = "kernels.json"  # each exported kernel's argument types: [kind, dtype, ndim] per argument


def _guard(name: str, fn: Callable[..., Any], args: list[list[Any]]) -> Callable[..., Any]:
    """``fn`` behind a check of its arguments: a compiled-ahead function trusts them blindly (an array of
    another type or layout is read as garbage, or crashes the process), so every array is made contiguous
    in the exported type (as numba's dispatcher would convert or refuse it) and its dimensions checked,
    every scalar converted."""
    import numpy as np

    lines, names = [], [f"a{i}" for i in range(len(args))]
    for a, (kind, dtype, ndim) in zip(names, args):
        if kind == "array":
            lines.append(f"    {a} = _c({a}, _np.{dtype})")
            lines.append(f"    if {a}.ndim != {ndim}:")
            lines.append(
                f"        raise TypeError('{name}: argument {a} has ' + str({a}.ndim) + ' dimensions, not {ndim}')"
            )
        else:
            lines.append(f"    {a} = {kind}({a})")
    sig = ", ".join(names)
    src = f"def {name}({sig}):\n" + "\n".join(lines) + f"\n    return _fn({sig})\n"
    ns: dict[str, Any] = {"_c": np.ascontiguousarray, "_np": np, "_fn": fn}
    exec(src, ns)  # noqa: S102 (generated from the build's own manifest)
    guarded: Callable[..., Any] = ns[name]
    return guarded


def aot_module() -> ModuleType | None:
    """The compiled module for this source, or None (not built, ``MOORING_KERNELS=jit``, or unloadable:
    then it is removed)."""
    if "module" in _loaded:
        return _loaded["module"]
    module = None
    if mode() == "auto":
        folder = aot_folder()
        path = _find(folder) if (folder / ".complete").is_file() else None
        if path is not None:
            try:
                spec = importlib.util.spec_from_file_location(MODULE, path)
                if spec is None or spec.loader is None:
                    raise ImportError(f"no loader for {path}")
                module = importlib.util.module_from_spec(spec)
                spec.loader.exec_module(module)
                manifest = json.loads((folder / MANIFEST).read_text())
                for name, args in manifest.items():
                    _guarded[name] = _guard(name, getattr(module, name), args)
            except (ImportError, OSError, ValueError, TypeError, AttributeError, SyntaxError):
                module = None
                _guarded.clear()
                shutil.rmtree(folder, ignore_errors=True)
    _loaded["module"] = module
    return module


def kernel_cache_dir() -> Path:
    """Where numba caches the just-in-time kernels: ``$NUMBA_CACHE_DIR`` if set, else
    ``$XDG_CACHE_HOME/mooring/numba`` (``~/.cache/mooring/numba``), else a per-user temporary folder."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"])
    for candidate in (cache_root() / "numba", Path(tempfile.gettempdir()) / f"mooring-numba-{os.getuid()}"):
        try:
            candidate.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(candidate, os.W_OK | os.X_OK):
            return candidate
    return Path(tempfile.mkdtemp(prefix="mooring-numba-"))


_numba_ready: list[Any] = []


def _njit() -> Any:
    """numba's ``njit``, its cache directory set outside the package (numba reads it at its import)."""
    if not _numba_ready:
        import numba

        if not getattr(numba.config, "CACHE_DIR", ""):
            setattr(numba.config, "CACHE_DIR", str(kernel_cache_dir()))  # noqa: B010 (numba's dynamic config)
        _numba_ready.append(numba.njit)
    return _numba_ready[0]


# (module, name, python function, numba options): every kernel, for the ahead-of-time build
REGISTRY: list[tuple[str, str, Callable[..., Any], dict[str, Any]]] = []


def kernel(**options: Any) -> Callable[[Callable[..., Any]], Any]:
    """Decorator of a compiled kernel (numba ``njit`` options: ``fastmath``, ``inline``): the ahead-of-time
    module's function of that name when it is loaded and has it, else the numba-compiled function."""

    def wrap(fn: Callable[..., Any]) -> Any:
        REGISTRY.append((fn.__module__, fn.__name__, fn, options))
        aot = aot_module()
        guarded = _guarded.get(_export_name(fn.__module__, fn.__name__)) if aot is not None else None
        if guarded is not None:
            return guarded
        if aot is not None:
            return fn  # only ever called by the module's kernels (compiled into them), not from Python
        return _njit()(cache=True, **options)(fn)

    return wrap


def _export_name(module: str, name: str) -> str:
    return f"{module.rsplit('.', 1)[-1].strip('_')}__{name.lstrip('_')}"


def build(folder: Path, signatures: dict[tuple[str, str], list[Any]], verbose: bool = False) -> Path:
    """Compile the kernels with their signatures (``{(module, name): [numba signature, ...]}``, the first of
    each exported) into ``folder``, staged beside it and moved in whole. Returns the module's path."""
    from numba.core import types
    from numba.pycc import CC  # deprecated by numba, still shipped; only the build uses it

    import perception._kernels  # noqa: F401 (the kernels' registry and their dispatchers)
    import perception.thin  # noqa: F401

    folder.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=".build-", dir=folder.parent))
    try:
        cc = CC(MODULE)
        cc.output_dir = str(stage)
        cc.verbose = verbose
        cc.target_cpu = "host"
        manifest: dict[str, list[list[Any]]] = {}
        for (module, name), sigs in signatures.items():
            dispatcher = getattr(sys.modules[module], name)
            arg_types: list[Any] = []
            kinds: list[list[Any]] = []
            for t in sigs[0].args:
                if isinstance(t, types.Array):
                    arg_types.append(t.copy(layout="C"))
                    kinds.append(["array", str(t.dtype), t.ndim])
                elif isinstance(t, types.Boolean):
                    arg_types.append(t)
                    kinds.append(["bool", "", 0])
                elif isinstance(t, types.Integer):
                    arg_types.append(types.int64)
                    kinds.append(["int", "", 0])
                elif isinstance(t, types.Float):
                    arg_types.append(types.float64)
                    kinds.append(["float", "", 0])
                else:
                    raise TypeError(f"{module}.{name}: argument type {t} cannot be exported")
            args = ", ".join(f"a{i}" for i in range(len(arg_types)))
            ns: dict[str, Any] = {"_target": dispatcher}
            exec(f"def trampoline({args}):\n    return _target({args})\n", ns)  # noqa: S102 (generated, fixed text)
            export = _export_name(module, name)
            cc.export(export, sigs[0].return_type(*arg_types))(ns["trampoline"])
            manifest[export] = kinds
        cc.compile()
        (stage / MANIFEST).write_text(json.dumps(manifest, indent=1))
        path = _find(stage)
        if path is None:
            raise RuntimeError("numba.pycc wrote no module")
        (stage / ".complete").write_text(aot_key())
        shutil.rmtree(folder, ignore_errors=True)
        os.replace(stage, folder)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    found = _find(folder)
    assert found is not None
    return found
