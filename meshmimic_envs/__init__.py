"""meshmimic-envs: terrain-aware humanoid imitation tasks from human motion captured with its scene.

``import meshmimic_envs`` registers the ``MeshMimic-<Scene>-v0`` Gymnasium environments.
"""

import os as _os

if "MUJOCO_GL" not in _os.environ and not _os.environ.get("DISPLAY"):
    _os.environ["MUJOCO_GL"] = (
        "egl"  # headless machines: offscreen rendering through EGL (before mujoco loads)
    )

# OpenMP threads (torch's, MKL's) sleep at barriers instead of spinning: on shared cores a spinning
# thread waits for a descheduled one and takes the cores from MuJoCo's threads (docs/training.md).
# libgomp reads it when it loads, i.e. before torch is imported.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from meshmimic_envs.errors import (  # noqa: F401
    AssetUnavailable,
    InvalidClip,
    InvalidMotion,
    InvalidTerrain,
    MeshMimicError,
    NameNotFound,
    RetargetFailed,
)

__version__ = "0.1.0"

from meshmimic_envs.envs.registration import register_envs as _register_envs  # noqa: E402

_register_envs()
