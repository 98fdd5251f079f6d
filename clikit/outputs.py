"""The CLI's output files (``--json``, ``--csv``, ``--html``): checked before any work, written atomically.

:class:`OutputFile` checks a requested path when it is made (not a directory, not a device, its folder a
folder that can be written) and, when the folder exists, already opens a temporary file beside the target,
so an unwritable folder is found before the scan is read. :meth:`OutputFile.commit` writes the content
to that temporary file and renames it over the target: a reader sees the old file or the whole new one,
never half of it (a full disk leaves the old file as it was). :meth:`OutputFile.discard` removes the
temporary file; :class:`Outputs` does that for every file not committed when its ``with`` block ends.
:func:`check_folder` does the same check for an output folder (``--out DIR``).
"""

from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path
from types import TracebackType

from clikit import interrupt
from clikit.quote import clip


class OutputError(ValueError):
    """An output path cannot be used or written; ``option`` is the argument that named it."""

    def __init__(self, option: str, path: str | Path, problem: str) -> None:
        self.option = option
        self.path = str(path)
        self.problem = problem
        shown = self.path if len(self.path) <= 240 else clip(self.path)
        super().__init__(f"{option} {shown} {problem}")


def _first_existing(folder: Path) -> Path:
    """The nearest of ``folder`` and its ancestors that exists as a name (a dangling or looping link counts)."""
    while not os.path.lexists(folder) and folder != folder.parent:
        folder = folder.parent
    return folder


def _not_a_folder(folder: Path) -> str:
    """Why the existing name ``folder`` cannot hold files."""
    if folder.is_symlink() and not folder.exists():
        return f"{folder} is a link that does not resolve (dangling, or a loop)"
    return f"{folder} is a file, not a folder"


def _can_make_folder_in(folder: Path) -> str | None:
    """None if a folder can be made in the existing folder ``folder`` (tried: a temporary one is made and
    removed), else the reason, lower case. A pseudo-filesystem (``/proc``, ``/sys``) takes no new folder
    even from root, whom ``os.access`` always answers yes."""
    try:
        os.rmdir(tempfile.mkdtemp(dir=folder, prefix=".probe-"))
    except OSError as exc:
        return (exc.strerror or str(exc)).lower()
    return None


def check_folder(option: str, path: Path) -> Path:
    """``path`` checked as an output folder before any work: an existing folder that can be written, or
    one that can be made (its first existing ancestor takes a new folder); :class:`OutputError` (one
    sentence, naming ``option``) otherwise. Nothing is left behind; returns ``path``."""
    try:
        if str(path) == "":
            raise OutputError(option, path, "is empty, not a folder")
        if path.exists() and not path.is_dir():
            raise OutputError(option, path, "is a file, not a folder")
        folder = _first_existing(path)
        if not folder.is_dir():
            raise OutputError(option, path, f"cannot be made: {_not_a_folder(folder)}")
        problem = _can_make_folder_in(folder)
        if problem is not None:
            where = "written" if folder == path else "made"
            raise OutputError(option, path, f"cannot be {where}: no folder can be made in {folder} ({problem})")
    except OSError as exc:  # ENAMETOOLONG, ELOOP, EACCES on stat
        raise OutputError(option, path, f"cannot be used ({(exc.strerror or str(exc)).lower()})") from None
    except ValueError as exc:  # an embedded NUL
        if isinstance(exc, OutputError):
            raise
        raise OutputError(option, clip(str(path)), "is not a usable path") from None
    return path


class OutputFile:
    """One requested output file (see the module docstring)."""

    def __init__(self, option: str, path: Path) -> None:
        self.option = option
        self.path = path
        self._tmp: str | None = None
        self._fd: int | None = None
        try:
            self._check()
        except OutputError:
            raise
        except OSError as exc:  # ENAMETOOLONG, ELOOP, EACCES on stat
            raise OutputError(option, path, f"cannot be used ({(exc.strerror or str(exc)).lower()})") from None
        except ValueError:  # an embedded NUL
            raise OutputError(option, clip(str(path)), "is not a usable path") from None

    def _check(self) -> None:
        path = self.path
        if str(path) in ("", ".") or path.name in ("", ".", ".."):
            raise OutputError(self.option, path, "names a folder, not a file")
        if path.exists():
            mode = path.stat().st_mode
            if stat.S_ISDIR(mode):
                raise OutputError(self.option, path, "is a directory, not a file")
            if not stat.S_ISREG(mode):
                raise OutputError(self.option, path, "is a device, FIFO or socket, not a regular file")
        folder = _first_existing(path.parent)
        if not folder.is_dir():
            raise OutputError(self.option, path, f"cannot be made: {_not_a_folder(folder)}")
        if not os.access(folder, os.W_OK | os.X_OK):
            raise OutputError(self.option, path, f"cannot be written: the folder {folder} is not writable")
        if folder != path.parent:  # the folders are made at commit: they must be possible now
            problem = _can_make_folder_in(folder)
            if problem is not None:
                raise OutputError(self.option, path, f"cannot be made: no folder can be made in {folder} ({problem})")
        if folder == path.parent:  # the folder exists: open the temporary file now, a real test of writing
            try:
                self._fd, self._tmp = tempfile.mkstemp(dir=folder, prefix=f".{path.name[:64]}.", suffix=".part")
            except OSError as exc:
                problem = f"cannot be written in {folder} ({(exc.strerror or str(exc)).lower()})"
                raise OutputError(self.option, path, problem) from None

    def same_as(self, other: Path) -> bool:
        """Whether this output would overwrite ``other`` (an input, or another output)."""
        try:
            return self.path.resolve() == other.resolve() or (other.exists() and self.path.samefile(other))
        except (OSError, ValueError, RuntimeError):  # RuntimeError: a symlink loop (Path.resolve, Python 3.11)
            return False

    def commit(self, content: str | bytes) -> Path:
        """Write ``content`` (text as UTF-8) to the target, atomically; :class:`OutputError` on failure
        (``KeyboardInterrupt`` after a Ctrl-C: nothing is committed then, :mod:`clikit.interrupt`)."""
        interrupt.check()
        data = content.encode("utf-8") if isinstance(content, str) else content
        try:
            if self._fd is None:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._fd, self._tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name[:64]}.")
            view = memoryview(data)
            while view:
                view = view[os.write(self._fd, view) :]
            os.fsync(self._fd)
            os.close(self._fd)
            self._fd = None
            tmp = self.temporary_path
            os.chmod(tmp, 0o644)
            os.replace(tmp, self.path)
            self._tmp = None
        except OSError as exc:
            self.discard()
            problem = f"could not be written ({(exc.strerror or str(exc)).lower()})"
            raise OutputError(self.option, self.path, problem) from None
        return self.path

    @property
    def temporary_path(self) -> Path:
        """The temporary file beside the target (opened now if it is not yet), for writers that need a name."""
        if self._tmp is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fd, self._tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name[:64]}.")
        return Path(self._tmp)

    def commit_written(self) -> Path:
        """Rename the temporary file (filled by another writer through :attr:`temporary_path`) over the target."""
        interrupt.check()
        try:
            if self._fd is not None:
                os.close(self._fd)
                self._fd = None
            os.chmod(self.temporary_path, 0o644)
            os.replace(self.temporary_path, self.path)
            self._tmp = None
        except OSError as exc:
            self.discard()
            problem = f"could not be written ({(exc.strerror or str(exc)).lower()})"
            raise OutputError(self.option, self.path, problem) from None
        return self.path

    def discard(self) -> None:
        """Remove the temporary file, if any (the target is left as it was)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        if self._tmp is not None:
            try:
                os.unlink(self._tmp)
            except OSError:
                pass
            self._tmp = None


class Outputs:
    """The run's requested output files by option name; a ``with`` block discards what was not committed."""

    def __init__(self, requested: dict[str, Path | None], inputs: tuple[Path, ...] = ()) -> None:
        self.files: dict[str, OutputFile] = {}
        try:
            for option, path in requested.items():
                if path is None:
                    continue
                out = OutputFile(option, path)
                self.files[option] = out
                for other_option, other in self.files.items():
                    if other is not out and out.same_as(other.path):
                        raise OutputError(option, path, f"is also given to {other_option}")
                for source in inputs:
                    if out.same_as(source):
                        raise OutputError(option, path, "is an input of this run and would be overwritten")
        except BaseException:
            self.close()
            raise

    def get(self, option: str) -> OutputFile | None:
        return self.files.get(option)

    def close(self) -> None:
        for out in self.files.values():
            out.discard()

    def __enter__(self) -> Outputs:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, value: BaseException | None, traceback: TracebackType | None
    ) -> None:
        self.close()
