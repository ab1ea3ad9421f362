"""The test session's environment, so that ``python -m pytest -q`` (the README's command) is
exactly what CI runs (``.ci/run`` only installs, then calls it).

Set here, before the package and numpy load:
- ``OMP_NUM_THREADS=1`` (and the BLAS twins): one thread per process, as CI and the env workers
  use; several BLAS threads on a loaded 2-core machine only fight;
- ``MUJOCO_GL=egl`` on headless machines (the package does the same at import);
- ``MESHMIMIC_CMU_DIR`` from the checkout's ``../shared/data/cmu`` when that folder exists and the
  variable is unset (the CMU BVH tests skip, and say how to get the clips, without it).

At session start the pinned third-party assets are fetched (a no-op on a warm cache), as CI did
with ``meshmimic assets fetch``.
"""

from __future__ import annotations

import os
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"

_REPO = Path(__file__).resolve().parents[1]
_CMU = _REPO.parent / "shared" / "data" / "cmu"
if not os.environ.get("MESHMIMIC_CMU_DIR") and _CMU.is_dir():
    os.environ["MESHMIMIC_CMU_DIR"] = str(_CMU)


def pytest_sessionstart(session) -> None:
    """Fetch (or verify in the cache) the pinned assets once, before any test needs them."""
    from meshmimic_envs import assets

    assets.fetch_all()


def pytest_report_header(config) -> list[str]:
    return [
        f"meshmimic: OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']} "
        f"MUJOCO_GL={os.environ.get('MUJOCO_GL')} "
        f"MESHMIMIC_CMU_DIR={os.environ.get('MESHMIMIC_CMU_DIR', '(unset: CMU tests skip)')}"
    ]
