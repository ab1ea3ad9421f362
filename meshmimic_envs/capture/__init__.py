"""Capture bundles (what reconstruction takes from the perception models) and synthetic captures."""

from meshmimic_envs.capture.bundle import CaptureBundle, CaptureTruth, save_truth  # noqa: F401
