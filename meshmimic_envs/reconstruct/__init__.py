"""Metric human-scene alignment and kinematic-consistency optimisation of monocular captures."""

from meshmimic_envs.reconstruct.config import ReconstructCfg, reconstruct_cfg  # noqa: F401
from meshmimic_envs.reconstruct.reconstruct import reconstruct  # noqa: F401
