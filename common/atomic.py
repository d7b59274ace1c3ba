"""Write files under a temporary name and rename them into place when complete.

Temporary names are hidden: `.<name>.<random>.part` beside the file (and folders
named the same way for `staged`), so `sweep_temporaries` can find the ones a killed
run left behind without touching anything else.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Iterator

from common.errors import InputError

TEMP_PREFIX = "."
TEMP_SUFFIX = ".part"
# What mkstemp and mkdtemp make of them: ".<name>." + random letters + ".part".
TEMP_NAME = re.compile(r"\..+\.\w+\.part")
LOCK_NAME = ".lidarcap.lock"


def _at(exc: OSError, path: str | Path) -> OSError:
    """The same error, reported at `path` (the name the user gave, not a temporary one)."""
    text = os.strerror(exc.errno) if exc.errno else str(exc)
    # OSError(errno, ...) builds the matching subclass (FileNotFoundError, ...).
    return OSError(exc.errno, text, str(path))


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a fresh temporary path beside `path` (no file there yet); on success rename
    the file written there onto `path`.

    On an exception the temporary file is removed and `path` is left untouched,
    so a reader never sees a half-written file. An OSError without a file name
    (a writer given an open handle, HDF5) or naming the temporary file is raised
    again naming `path`.

    The name is reserved with mkstemp and the empty file removed at once, so the writer
    creates it: opening mkstemp's file for writing truncates it, and ext4 then starts
    writing the whole file back when it is closed (auto_da_alloc, which guards
    replace-by-truncate): a 180 MB split file took 16-86 ms to close that way, 5 ms
    created afresh. The writer's file gets the permissions a plain open() gives.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f"{TEMP_PREFIX}{path.name}.", suffix=TEMP_SUFFIX, dir=path.parent)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise _at(exc, path) from exc
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    except BaseException as exc:
        tmp_path.unlink(missing_ok=True)
        if isinstance(exc, OSError) and exc.filename in (None, tmp, str(path)):
            raise _at(exc, path) from exc
        raise


def write_bytes(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text(path: str | Path, text: str) -> None:
    write_bytes(path, text.encode("utf-8"))


@contextlib.contextmanager
def staged(root: str | Path, name: str = "staged") -> Iterator[Path]:
    """Yield a hidden temporary folder inside `root` to write a set of outputs into.

    On success each entry of the folder is moved into `root` (replacing an older entry
    of that name, e.g. left by a run killed while moving); on an exception the folder is
    removed, so `root` never holds some of the outputs and not others. Errors naming a
    path in the folder are raised again naming the same path in `root`.
    """
    root = Path(root)
    stage = Path(tempfile.mkdtemp(prefix=f"{TEMP_PREFIX}{name}.", suffix=TEMP_SUFFIX, dir=root))
    try:
        try:
            yield stage
        except OSError as exc:
            where = Path(exc.filename) if isinstance(exc.filename, str) else None
            if where is not None and where.is_relative_to(stage):
                raise _at(exc, root / where.relative_to(stage)) from exc
            raise
        for entry in sorted(stage.iterdir()):
            target = root / entry.name
            if target.is_dir() and not target.is_symlink():
                shutil.rmtree(target)
            os.replace(entry, target)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def sweep_temporaries(root: str | Path) -> list[Path]:
    """Remove the temporary files and folders (`.*.part`) under `root` that interrupted writes
    left behind. Returns what was removed. Only safe while no one writes there (see `locked`)."""
    removed = []
    for top, dirs, files in os.walk(root):
        for name in files + dirs:
            if TEMP_NAME.fullmatch(name):
                p = Path(top) / name
                if name in dirs:
                    shutil.rmtree(p)
                else:
                    p.unlink()
                removed.append(p)
        dirs[:] = [d for d in dirs if not TEMP_NAME.fullmatch(d)]
    return removed


@contextlib.contextmanager
def locked(root: str | Path) -> Iterator[Path]:
    """Hold an exclusive lock on the folder `root` (created if missing) for the `with` block.

    The lock is a flock on `root/.lidarcap.lock`, which holds the owner's PID; the kernel
    drops it when the process dies, even by kill -9, so a stale file never blocks a rerun.
    Raises InputError at once, naming the owner's PID, when another process holds it.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    path = root / LOCK_NAME
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = os.read(fd, 32).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise InputError(f"{root} is in use by PID {owner}; wait for that run to end "
                             "or choose another --out") from None
        # The owner before us unlinks the file before unlocking: if we locked that unlinked
        # file, another process may already hold the new one, so lock again.
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield root
    finally:
        # Removed while still held, so the folder is left as the run made it.
        path.unlink(missing_ok=True)
        os.close(fd)
