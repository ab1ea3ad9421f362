"""Reward terms (BeyondMimic's tracking reward). The env sums ``weight * term`` and reports each
weighted term as ``info["reward_<name>"]``.

Tracking terms compare the robot with the reference *re-anchored* to the robot (BeyondMimic): the
reference bodies are moved so that the reference torso sits at the robot torso's xy and yaw, keeping
the reference heights::

    p^rel_b = (x_a, y_a, z^ref_a) + Rz(dyaw) (p^ref_b - p^ref_a),   q^rel_b = qz(dyaw) q^ref_b

The torso terms use the global reference pose. ``angle(q1, q2) = 2 acos |<q1, q2>|`` (rad).
"""

from __future__ import annotations

import math

import numpy as np


def tracking_errors(env) -> dict[str, float]:
    """The tracking errors of the current step (squared norms, means over the tracked bodies).

    - ``anchor_pos``: ``||p^ref_a - p_a||^2`` (m^2)
    - ``anchor_ori``: ``angle(q^ref_a, q_a)^2`` (rad^2)
    - ``body_pos``: ``mean_b ||p^rel_b - p_b||^2`` (m^2)
    - ``body_ori``: ``mean_b angle(q^rel_b, q_b)^2`` (rad^2)
    - ``body_lin_vel``: ``mean_b ||v^ref_b - v_b||^2`` ((m/s)^2, body origins, world frame)
    - ``body_ang_vel``: ``mean_b ||w^ref_b - w_b||^2`` ((rad/s)^2, world frame)
    - ``joint_pos``: ``mean_j (q^ref_j - q_j)^2``; ``joint_vel``: ``mean_j (dq^ref_j - dq_j)^2``
    """
    a, f, ref = env.anchor, env.frame, env.ref
    nb, nj = len(env.body_pos_w), len(env.joint_pos)
    # the torso terms on 3- and 4-vectors in Python floats: cheaper than NumPy calls
    px, py, pz = env.body_pos_w[a].tolist()
    rx, ry, rz = env.ref_body_pos_w[a].tolist()
    qw, qx, qy, qz = env.body_quat_w[a].tolist()
    sw, sx, sy, sz = env.ref_body_quat_w[a].tolist()
    anchor_dot = min(abs(sw * qw + sx * qx + sy * qy + sz * qz), 1.0)
    d_pos = env.ref_rel_body_pos_w - env.body_pos_w
    d_lin = env.ref_body_lin_vel_w - env.body_lin_vel_w
    d_ang = env.ref_body_ang_vel_w - env.body_ang_vel_w
    # angle(q^rel_b, q_b)^2 summed in Python floats over the B dot products (one NumPy product
    # and one reduction instead of five calls)
    ori_sq = 0.0
    for dot in np.add.reduce(env.ref_rel_body_quat_w * env.body_quat_w, 1).tolist():
        angle = 2.0 * math.acos(min(abs(dot), 1.0))
        ori_sq += angle * angle
    d_q, d_dq = ref.joint_pos[f] - env.joint_pos, ref.joint_vel[f] - env.joint_vel
    return {
        "anchor_pos": (rx - px) ** 2 + (ry - py) ** 2 + (rz - pz) ** 2,
        "anchor_ori": (2.0 * math.acos(anchor_dot)) ** 2,
        "body_pos": float(np.vdot(d_pos, d_pos)) / nb,
        "body_ori": ori_sq / nb,
        "body_lin_vel": float(np.vdot(d_lin, d_lin)) / nb,
        "body_ang_vel": float(np.vdot(d_ang, d_ang)) / nb,
        "joint_pos": float(d_q @ d_q) / nj,
        "joint_vel": float(d_dq @ d_dq) / nj,
    }


def anchor_pos_error_exp(env, std: float) -> float:
    """``exp(-||p^ref_a - p_a||^2 / std^2)``, torso position, std in m."""
    return math.exp(-env.errors["anchor_pos"] / std**2)


def anchor_ori_error_exp(env, std: float) -> float:
    """``exp(-angle(q^ref_a, q_a)^2 / std^2)``, torso orientation, std in rad."""
    return math.exp(-env.errors["anchor_ori"] / std**2)


def body_pos_error_exp(env, std: float) -> float:
    """``exp(-mean_b ||p^rel_b - p_b||^2 / std^2)`` over the tracked bodies, std in m."""
    return math.exp(-env.errors["body_pos"] / std**2)


def body_ori_error_exp(env, std: float) -> float:
    """``exp(-mean_b angle(q^rel_b, q_b)^2 / std^2)`` over the tracked bodies, std in rad."""
    return math.exp(-env.errors["body_ori"] / std**2)


def body_lin_vel_error_exp(env, std: float) -> float:
    """``exp(-mean_b ||v^ref_b - v_b||^2 / std^2)`` (world frame), std in m/s."""
    return math.exp(-env.errors["body_lin_vel"] / std**2)


def body_ang_vel_error_exp(env, std: float) -> float:
    """``exp(-mean_b ||w^ref_b - w_b||^2 / std^2)`` (world frame), std in rad/s."""
    return math.exp(-env.errors["body_ang_vel"] / std**2)


def action_rate_l2(env) -> float:
    """``||a_t - a_{t-1}||^2``."""
    d = env.action - env.prev_action
    return float(d @ d)


def joint_pos_limits(env) -> float:
    """``sum_j max(q_j - u_j, 0) + max(l_j - q_j, 0)`` (rad) against the soft limits ``[l, u]``,
    as ``sum_j max(|q_j - m_j| - h_j, 0)`` with the soft range's middle ``m`` and half-width
    ``h`` (a Python loop over 29 floats: cheaper than NumPy calls)."""
    total = 0.0
    for q, (mid, half) in zip(env.joint_pos.tolist(), env._soft_joint_mid_half, strict=True):
        excess = abs(q - mid) - half  # rad, > 0 outside
        if excess > 0.0:
            total += excess
    return total


def undesired_contacts(env) -> float:
    """Number of robot bodies other than the feet and hands that touch anything (count)."""
    return float(env.count_undesired_contacts())
