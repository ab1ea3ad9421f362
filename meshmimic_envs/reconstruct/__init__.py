"""Metric human-scene alignment and kinematic-consistency optimisation of monocular captures."""

from meshmimic_envs.reconstruct.config import (  # noqa: F401
    LEGACY_SETTINGS,
    ReconstructCfg,
    reconstruct_cfg,
)
from meshmimic_envs.reconstruct.reconstruct import reconstruct  # noqa: F401
