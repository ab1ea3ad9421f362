"""``.npz`` files whose bytes depend on the arrays alone.

``numpy.savez_compressed`` stamps every member with the current time (a zip entry's date), so
saving the same arrays twice gives different files, and a rebuilt scene would rewrite its tracked
``clip.npz``. :func:`savez_deterministic` writes the same members (``<name>.npy``, numpy's own
``.npy`` format, deflated) with a fixed date, in the given order: ``numpy.load`` reads it as
usual.
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Mapping

import numpy as np

ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)
"""The date of every member (the earliest a zip entry can hold)."""


def savez_deterministic(
    path: str | os.PathLike, arrays: Mapping[str, object], *, compress: bool = True
) -> None:
    """Write ``arrays`` (name -> array-like) to ``path`` as an ``.npz`` with fixed member dates.

    Same arrays, same bytes (given the same numpy and zlib)."""
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(path, mode="w", compression=method, allowZip64=True) as zf:
        for name, value in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=ZIP_EPOCH)
            info.compress_type = method
            info.external_attr = 0o600 << 16  # what numpy's members get (-rw-------)
            with zf.open(info, mode="w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)
