"""Reading ``.npy`` / ``.npz`` files from users without misleading errors.

``np.load`` reports any file that is neither an ``.npy`` nor a zip as "pickled data" when pickles
are off; these helpers look at the file's magic bytes first, so random bytes, text or an empty file
are reported as what they are, and never unpickle anything.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from meshmimic_envs.errors import MeshMimicError

NPY_MAGIC = b"\x93NUMPY"
ZIP_MAGICS = (b"PK\x03\x04", b"PK\x05\x06")


def _head(path: Path, error: type[MeshMimicError], what: str) -> bytes:
    if not path.exists():
        raise error(f"{path}: no such {what} file")
    if path.is_dir():
        raise error(f"{path}: is a folder, expected a {what} file")
    if not path.is_file():  # a FIFO or a device: reading it could block forever
        raise error(f"{path}: is not a regular file, expected a {what} file")
    try:
        with open(path, "rb") as f:
            return f.read(8)
    except OSError as exc:
        raise error(f"{path}: cannot be read: {exc.strerror or exc}") from exc


def check_npz(path: str | os.PathLike, error: type[MeshMimicError], what: str = "") -> Path:
    """Raise ``error`` unless ``path`` is an existing file that starts like a zip (an ``.npz``);
    ``what`` names the kind of file in messages (``clip``: "not a readable clip .npz")."""
    path = Path(path)
    head = _head(path, error, what or ".npz")
    label = f"{what} .npz" if what else ".npz"
    if not head:
        raise error(f"{path}: not a readable {label}: the file is empty")
    if not head.startswith(ZIP_MAGICS):
        kind = "it is an .npy array" if head.startswith(NPY_MAGIC) else "not a zip archive"
        raise error(f"{path}: not a readable {label}: {kind} (an .npz is a zip of .npy arrays)")
    return path


def load_npy(
    path: str | os.PathLike, error: type[MeshMimicError], what: str = ".npy"
) -> np.ndarray:
    """``np.load`` of an ``.npy`` array (no pickles), or ``error`` naming the file and problem."""
    path = Path(path)
    head = _head(path, error, what)
    if not head:
        raise error(f"{path}: is empty, expected a {what} file")
    if not head.startswith(NPY_MAGIC):
        kind = "an .npz archive" if head.startswith(ZIP_MAGICS) else "no .npy header"
        raise error(f"{path}: is not a {what} file ({kind})")
    try:
        arr = np.load(path, allow_pickle=False)
    except ValueError as exc:
        if "pickle" in str(exc):
            raise error(
                f"{path}: holds Python objects (pickled); expected a numeric array"
            ) from exc
        raise error(f"{path}: not a readable .npy file: {exc}") from exc
    except Exception as exc:  # truncated data, bad header
        raise error(f"{path}: not a readable .npy file: {type(exc).__name__}: {exc}") from exc
    return arr


def check_real(arr: np.ndarray, error: type[MeshMimicError], where: str) -> np.ndarray:
    """Raise ``error`` unless ``arr`` holds real numbers (ints, floats or bools)."""
    kind = np.asarray(arr).dtype.kind
    if kind not in "biuf":
        raise error(f"{where}: has dtype {np.asarray(arr).dtype}, expected real numbers")
    return arr
