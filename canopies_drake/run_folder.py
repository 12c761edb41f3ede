"""Run folders that appear complete or not at all.

A simulation run writes its outputs (``scenario.yaml``, ``timeseries.npz``, ``events.jsonl``,
``summary.json``, ``recording.html``, ...) into one folder ``<parent>/<name>/``::

    with RunFolder.create(parent_dir) as run:
        run.write_text("scenario.yaml", text)
        run.append_jsonl("events.jsonl", {"t": 0.1, "event": "grasp"})
        run.write_npz("timeseries.npz", t=t, q=q)
        run.write_json("summary.json", summary)
    print(run.final_path)

Guarantees:

* **Checked up front.** ``create`` makes the parent directory if it is missing and creates the
  working directory in it before the caller writes anything. A parent that cannot be created,
  is not a directory or is not writable raises one :class:`RunFolderError` naming it.
* **Never overwrites.** An explicit ``name`` that already exists raises
  :class:`RunFolderError` and the existing entry is left untouched. The default name is the
  local time ``YYYYmmdd-HHMMSS``, with ``-2``, ``-3``, ... appended when that name is taken by a
  finished run or by a run still being written, so two runs started in the same second get
  different folders.
* **All or nothing.** Files are written into a hidden directory ``.<name>.partial-<random>`` in
  the same parent. When the ``with`` block ends normally, every file and directory in it is
  fsynced and the directory is renamed (``os.rename``, atomic within one file system) to
  ``<parent>/<name>``. When the block raises, the hidden directory is removed and the exception
  propagates unchanged. Only a process killed mid-run leaves a ``.partial-`` directory behind,
  and that is never mistaken for a run.
* **Stays inside.** Every ``relname`` is a relative path inside the folder; absolute paths and
  ``..`` components raise :class:`ValueError`. Subdirectories are created as needed.

The existence check before the rename and the rename itself are two steps: if another process
creates the destination in between, the rename fails (and a default name moves on to the next
suffix) unless what it created is an empty directory, which ``os.rename`` replaces.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import time
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np


class RunFolderError(OSError):
    """A run folder cannot be created or finished; the message names the path at fault.

    It is an ``OSError`` because every cause is a file-system condition (parent not a directory,
    not writable, destination already exists), so callers that already handle ``OSError`` from
    file writes handle this too. Bad arguments (an invalid name or relname) raise ``ValueError``.
    """


def _timestamp() -> str:
    return time.strftime("%Y%m%d-%H%M%S")


def check_name(name: str) -> None:
    """Raises ValueError unless ``name`` can name a run folder: one path component, not hidden
    (``.x``, ``..``) and not empty."""
    if not name or name.startswith(".") or Path(name).name != name:
        raise ValueError(
            f"run folder name must be a single non-hidden path component, got {name!r}"
        )


def _partial_prefix(name: str) -> str:
    return f".{name}.partial-"


def _is_taken(name: str, entries: set[str]) -> bool:
    """Whether ``name`` is a finished run or a run being written among the parent's entries."""
    prefix = _partial_prefix(name)
    return name in entries or any(entry.startswith(prefix) for entry in entries)


def _free_name(parent: Path, base: str) -> str:
    try:
        entries = set(os.listdir(parent))
    except OSError as err:
        raise RunFolderError(f"cannot list run folder parent {parent}: {err.strerror}") from None
    candidate, suffix = base, 1
    while _is_taken(candidate, entries):
        suffix += 1
        candidate = f"{base}-{suffix}"
    return candidate


def _make_parent(parent: Path) -> None:
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise RunFolderError(f"run folder parent {parent} exists and is not a directory") from None
    except OSError as err:
        blocker = next((p for p in parent.parents if p.exists() and not p.is_dir()), None)
        reason = f"{blocker} is not a directory" if blocker else err.strerror
        raise RunFolderError(f"cannot create run folder parent {parent}: {reason}") from None


def _make_partial(parent: Path, name: str) -> Path:
    while True:
        path = parent / f"{_partial_prefix(name)}{secrets.token_hex(4)}"
        try:
            path.mkdir()
            return path
        except FileExistsError:
            continue
        except OSError as err:
            raise RunFolderError(f"cannot write a run folder in {parent}: {err.strerror}") from None


def _fsync_path(path: str) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_tree(root: Path) -> None:
    for dirpath, _dirnames, filenames in os.walk(root):
        for filename in filenames:
            _fsync_path(os.path.join(dirpath, filename))
        _fsync_path(dirpath)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"object of type {type(obj).__name__} is not JSON serializable")


class RunFolder:
    """One run's output folder, written in a hidden directory and published on success.

    Obtain it with :meth:`create` and use it as a context manager; see the module docstring for
    the guarantees. While the block runs, :attr:`path` is the hidden working directory and
    :attr:`final_path` the destination; after a successful exit both are the destination (for a
    default name, ``final_path`` moves to the next free suffix if another process took the name
    meanwhile). Writing after the block has ended raises ``ValueError``.
    """

    def __init__(self, partial_path: Path, final_path: Path, default_base: str | None) -> None:
        """Internal; use :meth:`create`, which checks the parent and makes ``partial_path``.

        ``default_base`` is the timestamp a default name was derived from, ``None`` for an
        explicit name.
        """
        self.path = partial_path
        self.final_path = final_path
        self._default_base = default_base
        self._open = True

    @classmethod
    def create(cls, parent_dir: str | os.PathLike[str], name: str | None = None) -> RunFolder:
        """Check ``parent_dir`` (creating it if missing), choose the name and make the work dir.

        ``name`` defaults to a timestamp, suffixed to be unique. An explicit ``name`` must be a
        single non-hidden path component (else ``ValueError``) and must not exist in the parent
        (else :class:`RunFolderError`). Use the result in a ``with`` statement: only leaving
        the block publishes or removes the working directory.
        """
        parent = Path(parent_dir).absolute()
        if name is not None:
            check_name(name)
        _make_parent(parent)
        default_base = None
        if name is None:
            default_base = _timestamp()
            name = _free_name(parent, default_base)
        elif os.path.lexists(parent / name):
            raise RunFolderError(f"run folder {parent / name} already exists")
        return cls(_make_partial(parent, name), parent / name, default_base)

    def __enter__(self) -> RunFolder:
        self._check_open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._open = False
        if exc is None:
            self._publish()
            return
        try:
            shutil.rmtree(self.path)
        except OSError as err:
            exc.add_note(f"could not remove partial run folder {self.path}: {err}")

    def _publish(self) -> None:
        """Flush the work dir to disk and rename it to ``final_path``; on failure remove it."""
        parent = self.final_path.parent
        try:
            _fsync_tree(self.path)
            while not self._rename_to_final():
                if self._default_base is None:
                    raise RunFolderError(
                        f"run folder {self.final_path} was created by someone else while this "
                        "run was being written; this run's files were discarded"
                    )
                self.final_path = parent / _free_name(parent, self._default_base)
        except BaseException:
            shutil.rmtree(self.path, ignore_errors=True)
            raise
        self.path = self.final_path
        _fsync_path(str(parent))

    def _rename_to_final(self) -> bool:
        """Rename the work dir to ``final_path``; ``False`` if that already exists."""
        if os.path.lexists(self.final_path):
            return False
        try:
            os.rename(self.path, self.final_path)
        except OSError as err:
            if os.path.lexists(self.final_path):
                return False
            raise RunFolderError(
                f"cannot rename {self.path} to {self.final_path}: {err.strerror}"
            ) from None
        return True

    def _check_open(self) -> None:
        if not self._open:
            raise ValueError(f"run folder {self.final_path} is already closed")

    def path_for(self, relname: str | os.PathLike[str]) -> Path:
        """Return where ``relname`` lives in the working directory, creating its subdirectories.

        For writers that need a file name (e.g. a recorder saving HTML). The path is valid only
        inside the ``with`` block; afterwards the file is under :attr:`final_path`.
        """
        self._check_open()
        rel = Path(relname)
        if rel.is_absolute() or ".." in rel.parts or not rel.parts:
            raise ValueError(
                f"relname must be a relative path inside the run folder, got {str(relname)!r}"
            )
        target = self.path / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        return target

    def write_text(self, relname: str | os.PathLike[str], text: str) -> None:
        """Write ``text`` as UTF-8 to ``relname``, replacing any earlier content."""
        self.path_for(relname).write_text(text, encoding="utf-8")

    def write_bytes(self, relname: str | os.PathLike[str], data: bytes) -> None:
        """Write ``data`` to ``relname``, replacing any earlier content."""
        self.path_for(relname).write_bytes(data)

    def write_json(self, relname: str | os.PathLike[str], obj: Any) -> None:
        """Write ``obj`` as JSON (indent 2, sorted keys, trailing newline) to ``relname``.

        NumPy arrays become nested lists and NumPy scalars Python numbers or bools.
        """
        text = json.dumps(obj, indent=2, sort_keys=True, default=_json_default)
        self.write_text(relname, text + "\n")

    def append_jsonl(self, relname: str | os.PathLike[str], obj: Any) -> None:
        """Append ``obj`` as one JSON line (sorted keys, NumPy values converted) to ``relname``."""
        line = json.dumps(obj, sort_keys=True, default=_json_default)
        with self.path_for(relname).open("a", encoding="utf-8") as f:
            f.write(line + "\n")

    def write_npz(self, relname: str | os.PathLike[str], **arrays: Any) -> None:
        """Write ``arrays`` with ``numpy.savez_compressed`` to exactly ``relname``.

        The name is used as given (NumPy would otherwise append ``.npz`` to a path without it);
        load it back with ``numpy.load``.
        """
        with self.path_for(relname).open("wb") as f:
            np.savez_compressed(f, **arrays)
