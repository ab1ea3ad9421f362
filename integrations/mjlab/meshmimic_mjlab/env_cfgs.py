"""The MeshMimic G1 tracking task: mjlab's own G1 tracking configuration (BeyondMimic's MDP) on a
MeshMimic scene's terrain, with the critic's height scan over it.

What changes against ``Mjlab-Tracking-Flat-Unitree-G1`` (everything else is mjlab's config as it is):

- ``scene_dir`` (a config field, default ``$MESHMIMIC_MJLAB_SCENE``): the folder written by
  ``meshmimic export mjlab``; it sets the motion file and the terrain.
- the terrain: the scene's floor plane and collision geoms (:mod:`meshmimic_mjlab.terrain`) instead
  of the flat plane; every env shares the one copy at the world origin (worlds do not collide with
  each other in MuJoCo Warp), so the reference needs no offset.
- a ``terrain_scan`` ray-cast sensor on the pelvis (mjlab's :class:`~mjlab.sensor.RayCastSensorCfg`,
  the grid the velocity task uses: 1.6 x 1.0 m at 0.1 m, yaw-aligned, terrain geoms only) and its
  ``height_scan`` term in the critic's observation (the actor's is mjlab's, unchanged, so the
  exported ONNX keeps mjlab's actor layout).
- contact buffers sized for hands and feet on boxes (``nconmax`` 35 -> 80, ``njmax`` 250 -> 500).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field, fields

from mjlab.envs import ManagerBasedRlEnvCfg
from mjlab.envs import mdp as envs_mdp
from mjlab.managers.observation_manager import ObservationTermCfg
from mjlab.sensor import GridPatternCfg, ObjRef, RayCastSensorCfg
from mjlab.tasks.tracking.config.g1.env_cfgs import unitree_g1_flat_tracking_env_cfg
from mjlab.tasks.tracking.mdp import MotionCommandCfg

from meshmimic_mjlab.scene import SCENE_ENV, load_scene_folder
from meshmimic_mjlab.terrain import scene_terrain_cfg

HEIGHT_SCAN_MAX_DISTANCE = 5.0
"""Ray length of the height scan, m; the term is scaled by its inverse (mjlab's convention)."""
NCONMAX, NJMAX = 80, 500


def _scene_from_env() -> str:
    return os.environ.get(SCENE_ENV, "")


@dataclass(kw_only=True)
class MeshMimicTrackingEnvCfg(ManagerBasedRlEnvCfg):
    """mjlab's :class:`~mjlab.envs.ManagerBasedRlEnvCfg` with the MeshMimic scene folder."""

    scene_dir: str = field(default_factory=_scene_from_env)
    """The MeshMimic scene folder (``meshmimic export mjlab``); default ``$MESHMIMIC_MJLAB_SCENE``.
    Setting it through the constructor (as mjlab's CLI does, ``--env.scene-dir DIR``) binds the
    motion file and the terrain to it; in code, call :meth:`bind_scene`."""

    def __post_init__(self) -> None:
        if self.scene_dir:
            self.bind_scene(self.scene_dir)

    def bind_scene(self, scene_dir: str | os.PathLike | None = None) -> MeshMimicTrackingEnvCfg:
        """Point the motion command and the terrain at ``scene_dir`` (default :attr:`scene_dir`,
        then ``$MESHMIMIC_MJLAB_SCENE``); returns ``self``.

        Raises:
            SceneFolderError: the folder is missing or malformed.
        """
        scene = load_scene_folder(scene_dir or self.scene_dir or None)
        self.scene_dir = str(scene.folder)
        self.scene.terrain = scene_terrain_cfg(str(scene.folder), scene.bounds)
        motion = self.commands["motion"]
        assert isinstance(motion, MotionCommandCfg)
        motion.motion_file = str(scene.motion_file)
        return self


def terrain_scan_cfg() -> RayCastSensorCfg:
    """The pelvis height scan (mjlab's ray-cast sensor) over the terrain geoms (group 0)."""
    return RayCastSensorCfg(
        name="terrain_scan",
        frame=ObjRef(type="body", name="pelvis", entity="robot"),
        ray_alignment="yaw",
        pattern=GridPatternCfg(size=(1.6, 1.0), resolution=0.1),
        max_distance=HEIGHT_SCAN_MAX_DISTANCE,
        exclude_parent_body=True,
        include_geom_groups=(0,),
    )


def meshmimic_g1_tracking_env_cfg(
    *,
    has_state_estimation: bool = True,
    play: bool = False,
    scene_dir: str | None = None,
    height_scan: bool = True,
) -> MeshMimicTrackingEnvCfg:
    """The MeshMimic G1 tracking config (see the module docstring).

    ``scene_dir`` None reads ``$MESHMIMIC_MJLAB_SCENE``; an unset or bad folder leaves the config
    unbound (with a warning for a bad one) so that the task still registers: building the env then
    says which folder to give.
    """
    base = unitree_g1_flat_tracking_env_cfg(has_state_estimation=has_state_estimation, play=play)
    values = {f.name: getattr(base, f.name) for f in fields(base) if f.init}
    cfg = MeshMimicTrackingEnvCfg(**values, scene_dir="")
    cfg.scene.terrain = scene_terrain_cfg("")
    cfg.sim.nconmax = max(cfg.sim.nconmax or 0, NCONMAX)
    cfg.sim.njmax = max(cfg.sim.njmax or 0, NJMAX)
    if height_scan:
        cfg.scene.sensors = tuple(cfg.scene.sensors or ()) + (terrain_scan_cfg(),)
        cfg.observations["critic"].terms["height_scan"] = ObservationTermCfg(
            func=envs_mdp.height_scan,
            params={"sensor_name": "terrain_scan"},
            scale=1.0 / HEIGHT_SCAN_MAX_DISTANCE,
        )
    cfg.scene_dir = scene_dir if scene_dir is not None else _scene_from_env()
    if cfg.scene_dir:
        try:
            cfg.bind_scene()
        except ValueError as exc:
            if scene_dir is not None:
                raise
            warnings.warn(f"${SCENE_ENV}: {exc}", stacklevel=2)
    return cfg
