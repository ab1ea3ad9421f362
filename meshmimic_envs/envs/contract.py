"""The policy observation contract: term order, sizes, state-estimation terms, reference window.

One definition that the env's config (:func:`~meshmimic_envs.envs.config.policy_terms`), the deploy
side (:mod:`meshmimic_envs.deploy.bundle`, :mod:`meshmimic_envs.deploy.observation`) and training
(:mod:`meshmimic_envs.train.warmstart`) import, so the robot computes the observation the policy was
trained on. It imports nothing beyond the standard library: a robot can use it without MuJoCo.

The ``policy`` group, in order (``_b``: the robot torso frame; sizes for the G1's 29 joints and the
default window of ``HISTORY_STEPS`` past and ``FUTURE_STEPS`` future reference frames)::

    ref_joint_pos     q^ref[t+k], k = -history..future (clamped to the clip)   (H+1+F)*29  rad
    ref_joint_vel     dq^ref[t+k]                                              (H+1+F)*29  rad/s
    ref_anchor_pos_b  R_a^T (p^ref_a - p_a)              state estimation      3           m
    ref_anchor_ori_b  6d(R_a^T R^ref_a)                                        6           -
    base_lin_vel_b    R_pelvis^T v_pelvis                state estimation      3           m/s
    base_ang_vel_b    the gyro (pelvis frame)                                  3           rad/s
    joint_pos_rel     q - q0                                                   29          rad
    joint_vel         dq                                                       29          rad/s
    last_action       a_{t-1}                                                  29          -
"""

from __future__ import annotations

from meshmimic_envs.errors import NameNotFound

NUM_JOINTS = 29
"""Actuated joints of the G1 (the action and every per-joint term)."""
HISTORY_STEPS = 5
"""Default past reference frames in the reference window terms."""
FUTURE_STEPS = 5
"""Default future reference frames in the reference window terms."""

POLICY_TERMS: tuple[str, ...] = (
    "ref_joint_pos",
    "ref_joint_vel",
    "ref_anchor_pos_b",
    "ref_anchor_ori_b",
    "base_lin_vel_b",
    "base_ang_vel_b",
    "joint_pos_rel",
    "joint_vel",
    "last_action",
)
"""The actor's terms in observation order (with state estimation)."""
REFERENCE_WINDOW_TERMS: tuple[str, ...] = ("ref_joint_pos", "ref_joint_vel")
"""Terms that hold ``history + 1 + future`` reference frames of 29 joint values each."""
STATE_ESTIMATION_TERMS: tuple[str, ...] = ("ref_anchor_pos_b", "base_lin_vel_b")
"""Terms that need the global torso position (motion capture on a real G1); a ``-NoStateEst``
policy (``state_estimation=False``) lacks them."""
FIXED_TERM_SIZES: dict[str, int] = {
    "ref_anchor_pos_b": 3,
    "ref_anchor_ori_b": 6,
    "base_lin_vel_b": 3,
    "base_ang_vel_b": 3,
    "joint_pos_rel": NUM_JOINTS,
    "joint_vel": NUM_JOINTS,
    "last_action": NUM_JOINTS,
}
"""Sizes of the policy terms outside the reference window."""
CRITIC_PRIVILEGED_TERMS: tuple[str, ...] = (
    "body_pos_b",
    "body_ori_b",
    "height_scan",
    "anchor_pos_w",
)
"""What the critic reads after the policy terms (simulation only; never on the robot)."""


def policy_term_names(*, state_estimation: bool = True) -> tuple[str, ...]:
    """The actor's terms in order; without the :data:`STATE_ESTIMATION_TERMS` when
    ``state_estimation`` is False."""
    return tuple(t for t in POLICY_TERMS if state_estimation or t not in STATE_ESTIMATION_TERMS)


def reference_window(history_steps: int = HISTORY_STEPS, future_steps: int = FUTURE_STEPS) -> range:
    """The frame offsets ``k`` of the reference window terms: ``-history .. future``."""
    return range(-history_steps, future_steps + 1)


def term_size(
    name: str, history_steps: int = HISTORY_STEPS, future_steps: int = FUTURE_STEPS
) -> int:
    """Length of policy term ``name``; raises :class:`~meshmimic_envs.errors.NameNotFound` listing
    the contract's terms."""
    if name in REFERENCE_WINDOW_TERMS:
        return (history_steps + 1 + future_steps) * NUM_JOINTS
    if name in FIXED_TERM_SIZES:
        return FIXED_TERM_SIZES[name]

    raise NameNotFound("policy observation term", name, POLICY_TERMS, "the observation contract")


def policy_layout(
    terms: tuple[str, ...] | list[str] | None = None,
    history_steps: int = HISTORY_STEPS,
    future_steps: int = FUTURE_STEPS,
) -> dict[str, list[int]]:
    """``{term: [start, stop]}`` of the concatenated policy observation, in the given order
    (default: :data:`POLICY_TERMS`)."""
    layout, start = {}, 0
    for name in POLICY_TERMS if terms is None else terms:
        stop = start + term_size(name, history_steps, future_steps)
        layout[name] = [start, stop]
        start = stop
    return layout


def observation_dim(
    terms: tuple[str, ...] | list[str] | None = None,
    history_steps: int = HISTORY_STEPS,
    future_steps: int = FUTURE_STEPS,
) -> int:
    """Length of the policy observation of ``terms`` (default: all of :data:`POLICY_TERMS`)."""
    names = POLICY_TERMS if terms is None else terms
    return sum(term_size(t, history_steps, future_steps) for t in names)
