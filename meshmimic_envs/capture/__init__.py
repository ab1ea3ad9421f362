"""Capture bundles (what reconstruction takes from the perception models) and synthetic captures."""

from meshmimic_envs.capture.bundle import (  # noqa: F401
    CaptureBundle,
    CaptureTruth,
    save_synthetic_truth,
    save_truth,
)
