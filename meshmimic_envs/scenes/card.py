"""The scene card (``scene.json``): what a build writes about a scene, with no timings and no
machine paths, so that a rebuild writes it again byte for byte."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from meshmimic_envs.assets import cache_dir, cmu_dir
from meshmimic_envs.errors import AssetUnavailable

TIMING_KEYS = frozenset({"timings", "seconds_per_frame"})
"""Keys of a build report that hold wall-clock times: left out of the card (a rebuild would
rewrite it)."""


def jsonable(obj):
    """``obj`` with arrays and numpy scalars turned into JSON values (lists, floats)."""
    return json.loads(json.dumps(obj, default=lambda o: np.asarray(o).tolist()))


def without_timings(obj):
    """``obj`` (JSON-like) without the :data:`TIMING_KEYS` at any depth."""
    if isinstance(obj, dict):
        return {k: without_timings(v) for k, v in obj.items() if k not in TIMING_KEYS}
    if isinstance(obj, list):
        return [without_timings(v) for v in obj]
    return obj


def portable_paths(obj):
    """``obj`` (JSON-like) with every string path under the asset cache written as
    ``$MESHMIMIC_CACHE/<relative>`` and under the CMU folder as ``$MESHMIMIC_CMU_DIR/<relative>``
    (a committed file names no machine's folders)."""
    named = [(cache_dir(), "$MESHMIMIC_CACHE")]
    try:
        named.append((cmu_dir(), "$MESHMIMIC_CMU_DIR"))
    except AssetUnavailable:
        pass
    roots = [(str(p), n) for folder, n in named for p in dict.fromkeys((folder, folder.resolve()))]

    def fix(value):
        if isinstance(value, dict):
            return {k: fix(v) for k, v in value.items()}
        if isinstance(value, list | tuple):
            return type(value)(fix(v) for v in value)
        if isinstance(value, str):
            for root, name in roots:
                if value.startswith(root + os.sep):
                    return name + "/" + Path(value).relative_to(root).as_posix()
        return value

    return fix(obj)
