"""Observation terms. Frames: ``_w`` world, ``_b`` the robot's torso (anchor) frame unless named
otherwise.

Notation: ``p_a, R_a`` the robot torso position and rotation, ``p^ref_a, R^ref_a`` the reference
torso at the current frame, ``q`` joint positions, ``q0`` the default pose (plus the episode's joint
offsets)."""

from __future__ import annotations

import numpy as np


def reads(attribute: str):
    """Mark a term that returns the env's array ``env.<attribute>`` unchanged: the env then reads
    all such attributes at once (one ``operator.attrgetter``) instead of calling each term."""

    def mark(func):
        func.reads = attribute
        return func

    return mark


@reads("ref_joint_pos_window")
def ref_joint_pos(env) -> np.ndarray:
    """``q^ref[t+k]``, ``k = -history..future`` (rad), frames clamped to the clip; ``(H*29,)``."""
    return env.ref_joint_pos_window  # env.ref.joint_pos_horizon[env.frame]


@reads("ref_joint_vel_window")
def ref_joint_vel(env) -> np.ndarray:
    """``dq^ref[t+k]`` for ``k = -history..future`` (rad/s), frames clamped to the clip;
    ``(H*29,)``."""
    return env.ref_joint_vel_window  # env.ref.joint_vel_horizon[env.frame]


@reads("ref_anchor_pos_b")
def ref_anchor_pos_b(env) -> np.ndarray:
    """``R_a^T (p^ref_a - p_a)``: the reference torso position in the robot torso frame (m);
    ``(3,)``."""
    return env.ref_anchor_pos_b  # computed once per step with the other torso-frame terms


@reads("ref_anchor_ori_b")
def ref_anchor_ori_b(env) -> np.ndarray:
    """``6d(R_a^T R^ref_a)``: the reference torso orientation in the robot torso frame; ``(6,)``."""
    return env.ref_anchor_ori_b


@reads("root_lin_vel_b")
def base_lin_vel_b(env) -> np.ndarray:
    """``R_pelvis^T v_pelvis``: pelvis linear velocity in the pelvis frame (m/s); ``(3,)``."""
    return env.root_lin_vel_b


@reads("root_ang_vel_b")
def base_ang_vel_b(env) -> np.ndarray:
    """``omega_pelvis`` in the pelvis frame (rad/s, the gyro reading); ``(3,)``."""
    return env.root_ang_vel_b


def joint_pos_rel(env) -> np.ndarray:
    """``q - q0``: joint positions relative to the default pose (rad); ``(29,)``."""
    return env.joint_pos - env.default_joint_pos


@reads("joint_vel")
def joint_vel(env) -> np.ndarray:
    """``dq``: joint velocities (rad/s); ``(29,)``."""
    return env.joint_vel


@reads("action")
def last_action(env) -> np.ndarray:
    """``a_{t-1}``: the action applied in the last step (0 after a reset); ``(29,)``."""
    return env.action


@reads("body_pos_b_flat")
def body_pos_b(env) -> np.ndarray:
    """``R_a^T (p_b - p_a)`` for the tracked bodies (m), flattened; ``(B*3,)``."""
    return env.body_pos_b_flat  # env.body_pos_b.ravel(), a view


@reads("body_ori_b")
def body_ori_b(env) -> np.ndarray:
    """``6d(R_a^T R_b)`` for the tracked bodies, flattened; ``(B*6,)``."""
    return env.body_ori_b


@reads("height_scan_values")
def height_scan(env) -> np.ndarray:
    """``z_a - h(x_a + Rz(yaw_a) g_i)``: torso height above the terrain at a yaw-aligned grid
    ``g_i`` around the torso (m), row-major over the grid; ``(n*n,)``. Computed with the step's
    other quantities (``envs/kernel.py``); equal to ``env.anchor_z - env.scan_heights()``."""
    return env.height_scan_values


@reads("anchor_pos_w")
def anchor_pos_w(env) -> np.ndarray:
    """``p_a``: the global torso position (m); ``(3,)``."""
    return env.anchor_pos_w
