"""MeshMimic scenes as mjlab 1.6.0 tracking tasks.

``import meshmimic_mjlab`` (or ``import mjlab``, through the ``mjlab.tasks`` entry point) registers
in mjlab's registry:

- ``Mjlab-MeshMimic-Tracking-G1``: mjlab's G1 tracking config on a MeshMimic scene's terrain, the
  critic with a height scan over it; its play variant is ``load_env_cfg(task, play=True)``.
- ``Mjlab-MeshMimic-Tracking-G1-No-State-Estimation``: the same without the actor's anchor position
  and base linear velocity (mjlab's variant of that name).

The scene folder (``meshmimic export mjlab --scene CB2 --out DIR``) is the config field
``scene_dir``, default ``$MESHMIMIC_MJLAB_SCENE`` (read at import).
"""

from __future__ import annotations

from mjlab.tasks.registry import list_tasks, register_mjlab_task
from mjlab.tasks.tracking.config.g1.rl_cfg import unitree_g1_tracking_ppo_runner_cfg
from mjlab.tasks.tracking.rl import MotionTrackingOnPolicyRunner

from meshmimic_mjlab.env_cfgs import MeshMimicTrackingEnvCfg, meshmimic_g1_tracking_env_cfg
from meshmimic_mjlab.scene import SCENE_ENV, SceneFolder, SceneFolderError, load_scene_folder

__version__ = "0.1.0"

TASK_ID = "Mjlab-MeshMimic-Tracking-G1"
TASK_ID_NO_STATE_EST = "Mjlab-MeshMimic-Tracking-G1-No-State-Estimation"
EXPERIMENT_NAME = "meshmimic_g1_tracking"


def _rl_cfg():
    cfg = unitree_g1_tracking_ppo_runner_cfg()
    cfg.experiment_name = EXPERIMENT_NAME
    return cfg


def _register() -> None:
    for task_id, state_est in ((TASK_ID, True), (TASK_ID_NO_STATE_EST, False)):
        if task_id in list_tasks():
            continue
        register_mjlab_task(
            task_id=task_id,
            env_cfg=meshmimic_g1_tracking_env_cfg(has_state_estimation=state_est),
            play_env_cfg=meshmimic_g1_tracking_env_cfg(has_state_estimation=state_est, play=True),
            rl_cfg=_rl_cfg(),
            runner_cls=MotionTrackingOnPolicyRunner,
        )


_register()

__all__ = [
    "EXPERIMENT_NAME",
    "SCENE_ENV",
    "TASK_ID",
    "TASK_ID_NO_STATE_EST",
    "MeshMimicTrackingEnvCfg",
    "SceneFolder",
    "SceneFolderError",
    "load_scene_folder",
    "meshmimic_g1_tracking_env_cfg",
]
