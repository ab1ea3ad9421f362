"""Termination terms (BeyondMimic): failures end an episode (``terminated``); the clip's end
truncates it.

Heights are compared with the global reference (the re-anchoring of :mod:`.rewards` keeps reference
heights)."""

from __future__ import annotations


def bad_anchor_pos_z(env, threshold: float) -> bool:
    """``|z^ref_a - z_a| > threshold``: torso height error, m."""
    ref_z = env.ref.body_pos_w.item(env.frame, env.anchor, 2)
    return abs(ref_z - env.anchor_pos_w.item(2)) > threshold


def bad_anchor_ori(env, threshold: float) -> bool:
    """``|g^ref_z - g_z| > threshold`` with ``g = R_a^T (0, 0, -1)`` the gravity direction in the
    torso frame."""
    return abs(env.ref.anchor_mat.item(env.frame, 2, 2) - env.anchor_mat_w.item(2, 2)) > threshold


def bad_ee_pos_z(env, threshold: float) -> bool:
    """``max_e |z^ref_e - z_e| > threshold`` over the end effectors (feet, hands), m."""
    for ref_z, z in zip(env.ref_ee_pos_z, env.ee_pos_z, strict=True):  # Python floats
        if abs(ref_z - z) > threshold:
            return True
    return False


def time_out(env) -> bool:
    """``t >= T - 1``: the reference clip has ended (truncation, not failure)."""
    return env.frame >= env.ref.num_frames - 1
