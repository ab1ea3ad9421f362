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
    """``||a_t - a_{t-1}||^2`` (computed with the step's other squared norms)."""
    return env.action_rate_sq


def joint_pos_limits(env) -> float:
    """``sum_j max(q_j - u_j, 0) + max(l_j - q_j, 0)`` (rad) against the soft limits ``[l, u]``,
    as ``sum_j max(|q_j - m_j| - h_j, 0)`` with the soft range's middle ``m`` and half-width
    ``h`` (computed with the step's other sums)."""
    return env.joint_limit_excess


def undesired_contacts(env) -> float:
    """Number of robot bodies other than the feet and hands that touch anything (count), in the
    contacts of the step's last substep (``env.undesired_contact_count``)."""
    return float(env.undesired_contact_count)
