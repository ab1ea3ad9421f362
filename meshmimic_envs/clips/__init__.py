"""Reference clips: the format (:class:`Clip`), G1 forward kinematics, resampling, mjlab motion
I/O."""

from meshmimic_envs.clips.clip import Clip  # noqa: F401
from meshmimic_envs.clips.kinematics import clip_from_qpos, qpos_from_clip  # noqa: F401
from meshmimic_envs.clips.mjlab_motion import export_mjlab_motion, import_mjlab_motion  # noqa: F401
from meshmimic_envs.clips.resample import resample_clip  # noqa: F401
