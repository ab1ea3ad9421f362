"""Deploying tracking policies on the Unitree G1: ONNX bundles, the 50 Hz controller, safety,
backends.

Optional dependencies (torch for exporting, ``unitree_sdk2py`` for DDS) are imported by the modules
that need them; ``from meshmimic_envs.deploy import G1Controller, load_bundle`` needs neither.
"""

from meshmimic_envs.deploy.bundle import (
    BundleMetadata,
    PolicyBundle,
    check_metadata,
    g1_metadata,
    load_bundle,
    policy_layout,
)
from meshmimic_envs.deploy.controller import ControllerCfg, G1Controller, Mode
from meshmimic_envs.deploy.observation import ObservationBuilder, RobotState
from meshmimic_envs.deploy.safety import SafetyCfg, SafetyMonitor

__all__ = [
    "BundleMetadata",
    "ControllerCfg",
    "G1Controller",
    "Mode",
    "ObservationBuilder",
    "PolicyBundle",
    "RobotState",
    "SafetyCfg",
    "SafetyMonitor",
    "check_metadata",
    "g1_metadata",
    "load_bundle",
    "policy_layout",
]
