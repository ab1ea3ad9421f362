"""Atomic file writes: write to a temporary file beside the target, then rename it into place.

A failure at any point (an exception while writing, a crash) leaves the existing file untouched
and no temporary file behind; readers see either the old file or the complete new one, never half
of it.
Folders that change as a whole (scenes, policy bundles, LeRobot datasets) go through
:func:`atomic_dir`: they are written into a temporary sibling folder that then replaces the old one
(an atomic exchange on Linux, else two renames with the old folder kept aside until the new one is
in place).
"""

from __future__ import annotations

import ctypes
import json
import os
import shutil
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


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
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        dir=path.parent,
        prefix=f".{path.name}-",
        suffix=suffix if suffix is not None else path.suffix,
    )
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes the file private; give it the usual mode
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically; returns ``path``."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json_atomic(path: str | os.PathLike, data, *, indent: int = 2) -> Path:
    """Write ``data`` as JSON to ``path`` atomically; returns ``path``."""
    return write_text_atomic(path, json.dumps(data, indent=indent) + "\n")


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
    old = target.parent / f".{target.name}.old-{os.getpid()}-{id(new):x}"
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
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}-"))
    try:
        yield tmp
        _publish_modes(tmp)
        replace_dir(tmp, folder)  # tmp now holds the old folder (if any), removed below
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
