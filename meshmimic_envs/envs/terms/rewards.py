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


def step_errors(env) -> tuple[dict[str, float], float, float]:
    """The tracking errors of the current step (squared norms, means over the tracked bodies), the
    squared action change ``||a_t - a_{t-1}||^2`` and the soft joint-limit excess (rad, see
    :func:`joint_pos_limits`).

    - ``anchor_pos``: ``||p^ref_a - p_a||^2`` (m^2)
    - ``anchor_ori``: ``angle(q^ref_a, q_a)^2`` (rad^2)
    - ``body_pos``: ``mean_b ||p^rel_b - p_b||^2`` (m^2)
    - ``body_ori``: ``mean_b angle(q^rel_b, q_b)^2`` (rad^2)
    - ``body_lin_vel``: ``mean_b ||v^ref_b - v_b||^2`` ((m/s)^2, body origins, world frame)
    - ``body_ang_vel``: ``mean_b ||w^ref_b - w_b||^2`` ((rad/s)^2, world frame)
    - ``joint_pos``: ``mean_j (q^ref_j - q_j)^2``; ``joint_vel``: ``mean_j (dq^ref_j - dq_j)^2``

    Reads the env's per-step quantities (``MeshMimicEnv._read_step``, which also writes the
    re-anchored ``p^rel_b`` into the frame's reference row). One buffer holds the soft-limit
    middle minus ``q`` (turned into ``max(|m - q| - h, 0)``), the vector ``ref - robot`` over the
    readout's :data:`~meshmimic_envs.envs.readout.ERROR_BLOCKS` and ``a_t -
    a_{t-1}`` (squared in place), then the products of each body's quaternion with the
    reference's ``q^ref_b`` and ``k q^ref_b``; one ``reduceat`` sums every block. The torso terms
    run on Python floats."""
    nb, nj = env.num_tracked_bodies, env.num_joints
    px, py, pz, qw, qx, qy, qz = env._floats[:7]  # robot torso position, quaternion (wxyz)
    rx, ry, rz, sw, sx, sy, sz = env.ref_anchor_floats[:7]
    anchor_dot = min(abs(sw * qw + sx * qx + sy * qy + sz * qz), 1.0)
    # the frame's rows of env._diff_ref and ref.body_quat_yaw_basis
    _, _, _, diff_ref, quat_basis, _ = env._frame_rows[env.frame]
    # the frame's error row holds p^rel_b (written by _read_step): body pos p^rel_b - p_b
    np.subtract(diff_ref, env.readout.differences, out=env._diff_part)
    np.subtract(env.action, env.prev_action, out=env._action_part)
    sq = env._square_part
    np.multiply(sq, sq, out=sq)
    limit = env._limit_part
    np.abs(limit, out=limit)
    limit -= env.soft_joint_half
    np.maximum(limit, 0.0, out=limit)
    np.multiply(quat_basis, env._body_quat_w2, out=env._quat_part)
    sums = np.add.reduceat(env._sq, env._sum_starts).tolist()
    limit_excess, joint_pos, joint_vel, body_pos, lin_vel, ang_vel, action_rate = sums[:7]
    # <q^rel_b, q_b> = cos(dyaw/2) <q^ref_b, q_b> + sin(dyaw/2) <k q^ref_b, q_b>
    ch, sh = env.yaw_half_cos_sin
    acos, half_angles_sq = math.acos, 0.0
    for a, b in zip(sums[7::2], sums[8::2], strict=True):  # angle = 2 acos(min(|dot|, 1))
        dot = abs(ch * a + sh * b)
        if dot < 1.0:  # else the half-angle is 0
            half = acos(dot)
            half_angles_sq += half * half
    ori_sq = 4.0 * half_angles_sq  # scaling by 4 is exact
    errors = {
        "anchor_pos": (rx - px) ** 2 + (ry - py) ** 2 + (rz - pz) ** 2,
        "anchor_ori": (2.0 * math.acos(anchor_dot)) ** 2,
        "body_pos": body_pos / nb,
        "body_ori": ori_sq / nb,
        "body_lin_vel": lin_vel / nb,
        "body_ang_vel": ang_vel / nb,
        "joint_pos": joint_pos / nj,
        "joint_vel": joint_vel / nj,
    }
    return errors, action_rate, limit_excess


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
