"""Atomic file writes: write to a temporary file beside the target, then rename it into place.

A failure at any point (an exception while writing, a crash) leaves the existing file untouched
and no temporary file behind; readers see either the old file or the complete new one, never half
of it.
Folders that change as a whole (scenes, policy bundles, LeRobot datasets) go through
:func:`atomic_dir`: they are written into a temporary sibling folder that then replaces the old one
(an atomic exchange on Linux, else two renames with the old folder kept aside until the new one is
in place).

Interrupted writes: temporaries are named ``.<name>.partial-XXXXXXXX`` and their writer holds an
``flock`` on them while it works (the kernel drops it when the process dies, SIGKILL included).
The next write to the same target removes every such sibling whose lock it can take: what a killed
writer left behind is cleaned, what a live writer is still writing is not.
Writers that read-modify-write a folder (appends to a LeRobot dataset) also hold
:func:`folder_lock`, an inter-process lock (``filelock``) keyed by the folder's resolved path, so
concurrent appends are serialised instead of losing each other's episodes.
"""

from __future__ import annotations

import ctypes
import json
import os
import re
import shutil
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from meshmimic_envs.errors import InvalidOutput

try:
    import fcntl
except ImportError:  # not POSIX: no stale-partial detection, temporaries are still removed on error
    fcntl = None

PARTIAL = ".partial-"
"""Marker in the name of a temporary file or folder: ``.<target name>.partial-XXXXXXXX``."""
LOCK_SUFFIX = ".lock"


def _partial_prefix(target: Path) -> str:
    return f".{target.name}{PARTIAL}"


def _hold(path: Path) -> int | None:
    """Open ``path`` and take an exclusive non-blocking flock on it; the fd, or None if another
    process holds it (or locks are unavailable)."""
    if fcntl is None:
        return None
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


def _release(fd: int | None) -> None:
    if fd is not None:
        os.close(fd)  # closing the last fd drops the flock


def clean_partials(target: str | os.PathLike) -> list[Path]:
    """Remove the temporaries beside ``target`` that a killed writer left (``.<name>.partial-*``
    that no live process holds); returns what was removed."""
    target = Path(target)
    if fcntl is None or not target.parent.is_dir():
        return []
    pattern = re.compile(re.escape(_partial_prefix(target)) + r"[A-Za-z0-9_]{8}(\.[^/]*)?$")
    removed = []
    for entry in target.parent.iterdir():
        if not pattern.match(entry.name) or entry.is_symlink():
            continue
        fd = _hold(entry)
        if fd is None:
            continue  # a live writer's
        try:
            if entry.is_dir():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink(missing_ok=True)
            removed.append(entry)
        finally:
            _release(fd)
    return removed


def lock_file(folder: str | os.PathLike) -> Path:
    """The lock file of :func:`folder_lock` for ``folder`` (whose parent must exist):
    ``<tempdir>/meshmimic-locks/<name>-<sha256 of the resolved path>.lock``."""
    import hashlib

    folder = Path(folder)
    resolved = folder.parent.resolve() / folder.name
    digest = hashlib.sha256(os.fsencode(resolved)).hexdigest()[:20]
    locks = Path(tempfile.gettempdir()) / "meshmimic-locks"
    locks.mkdir(mode=0o777, exist_ok=True)
    return locks / f"{folder.name[:40]}-{digest}{LOCK_SUFFIX}"


@contextmanager
def folder_lock(folder: str | os.PathLike, *, timeout: float = -1) -> Iterator[Path]:
    """Hold an exclusive inter-process lock on ``folder`` for a read-modify-write of the whole
    folder; ``timeout`` s (-1: wait as long as it takes).

    The lock is ``filelock`` on :func:`lock_file` (in the temp folder, named after the folder's
    resolved path, so nothing is added beside the data): every process of this machine that
    writes the same folder, by whatever path, takes the same lock. Writers on other machines
    sharing a network file system are not serialised.
    """
    from filelock import FileLock, Timeout

    folder = Path(folder)
    _make_parent(folder)
    lock_path = lock_file(folder)
    lock = FileLock(str(lock_path), timeout=timeout)
    try:
        lock.acquire()
    except Timeout as exc:
        raise InvalidOutput(
            f"{folder}: another writer holds {lock_path} (waited {timeout} s)"
        ) from exc
    try:
        yield lock_path
    finally:
        lock.release()


def _make_parent(path: Path) -> None:
    """``mkdir -p`` of ``path``'s folder, or :class:`InvalidOutput` naming the part in the way."""

    for parent in [*reversed(path.parents)]:
        if parent.exists() and not parent.is_dir():
            raise InvalidOutput(f"{path}: cannot write it, {parent} is a file, not a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InvalidOutput(f"{path}: cannot create its folder: {exc.strerror or exc}") from exc


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path in ``path``'s folder; on a clean exit it replaces ``path``.

    ``suffix`` (default: the target's) matters to writers that choose a format or add an extension
    by it (``np.savez`` appends ``.npz`` to a name without it).
    """

    path = Path(path)
    if path.is_dir():
        raise InvalidOutput(f"{path}: is a folder; give a file path")
    if path.exists() and not path.is_file():  # a device, FIFO or socket: never replace it
        raise InvalidOutput(f"{path}: is not a regular file; give a file path")
    _make_parent(path)
    clean_partials(path)
    fd, tmp = tempfile.mkstemp(
        dir=path.parent,
        prefix=_partial_prefix(path),
        suffix=suffix if suffix is not None else path.suffix,
    )
    os.close(fd)
    held = _hold(Path(tmp))  # marks it as a live writer's until we are done
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes the file private; give it the usual mode
        os.replace(tmp, path)
    finally:
        _release(held)
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically; returns ``path``."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json_atomic(path: str | os.PathLike, data, *, indent: int = 2, default=None) -> Path:
    """Write ``data`` as JSON to ``path`` atomically; returns ``path``. ``default`` converts what
    JSON cannot hold (``json.dumps``'s argument; ``str`` writes paths as text)."""
    return write_text_atomic(path, json.dumps(data, indent=indent, default=default) + "\n")


_RENAME_EXCHANGE = 2  # linux/fs.h


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux ``renameat2(RENAME_EXCHANGE)``); False if unsupported."""
    if sys.platform != "linux":
        return False
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd = -100
    return renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), _RENAME_EXCHANGE) == 0


def replace_dir(new: str | os.PathLike, target: str | os.PathLike) -> None:
    """Put folder ``new`` in place of ``target``; afterwards ``new`` holds the old contents (or is
    gone, when ``target`` did not exist).

    An atomic exchange where the OS has one (readers see the old or the new folder, never neither);
    elsewhere two renames, the old folder kept aside until the second one has succeeded and put
    back if it fails.
    """
    new, target = Path(new), Path(target)
    if not target.exists():
        os.replace(new, target)
        return
    if _exchange(new, target):
        return
    old = Path(tempfile.mkdtemp(dir=target.parent, prefix=_partial_prefix(target)))
    os.rmdir(old)  # a free name a killed swap leaves as a partial, cleaned by the next writer
    os.replace(target, old)
    try:
        os.replace(new, target)
    except OSError:
        os.replace(old, target)
        raise
    os.replace(old, new)


def _publish_modes(folder: Path) -> None:
    """Give a temp folder and its files the usual modes (mkdtemp/mkstemp make them private)."""
    umask = _umask()
    for path in [folder, *folder.rglob("*")]:
        if not path.is_symlink():
            os.chmod(path, (0o777 if path.is_dir() else 0o666) & ~umask)


@contextmanager
def atomic_dir(folder: str | os.PathLike) -> Iterator[Path]:
    """Yield an empty temporary folder beside ``folder``; on a clean exit it replaces ``folder`` as
    a whole (see :func:`replace_dir`).

    On an exception the temporary folder is removed and ``folder`` is left exactly as it was.
    """

    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InvalidOutput(f"{folder}: is a file; give a folder path")
    _make_parent(folder)
    clean_partials(folder)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=_partial_prefix(folder)))
    held = _hold(tmp)  # marks it as a live writer's; a folder fd keeps its lock across the swap
    try:
        yield tmp
        _publish_modes(tmp)
        replace_dir(tmp, folder)  # tmp now holds the old folder (if any), removed below
    finally:
        try:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)
        finally:
            _release(held)
