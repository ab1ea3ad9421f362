"""Deploying tracking policies on the Unitree G1: ONNX bundles, the 50 Hz controller, safety,
backends.

Heavy or optional dependencies (onnxruntime, torch, ``unitree_sdk2py``) are imported by the modules
that need them, so ``import meshmimic_envs.deploy`` stays cheap.
"""

from meshmimic_envs.deploy.bundle import (  # noqa: F401
    BundleMetadata,
    PolicyBundle,
    check_metadata,
    g1_metadata,
    load_bundle,
    policy_layout,
)
