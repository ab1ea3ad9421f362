"""A one-handed safety vault over a box, authored from a contact plan (SV1, SV2).

The plan starts mid-run (two strides before t = 0, so both feet already swing at the first frame),
takes off from the foot opposite the supporting hand, plants the hand on the box top, swings the
tucked legs over and lands beyond the box; ``hand="right"`` is the mirror image. See
docs/human.md, "Authored motions".
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from meshmimic_envs.errors import InvalidConfig, NameNotFound
from meshmimic_envs.human.motion import HumanMotion
from meshmimic_envs.motions.author import AUTHORED_FPS, author_clearing, authored_source
from meshmimic_envs.motions.plan import (
    GRAVITY,
    AuthoredMotion,
    Box,
    Contact,
    ContactPlan,
    Phase,
    swap_sides,
)
from meshmimic_envs.motions.skeleton import STAND_PELVIS_Z
from meshmimic_envs.motions.trajectory import PelvisTrajectory


def author_safety_vault(
    box_height: float = 0.55,
    *,
    box_depth: float = 0.35,
    box_width: float = 0.8,
    box_front_x: float = 2.6,
    hand: Literal["left", "right"] = "left",
    approach_speed: float = 2.5,
    pelvis_clearance: float = 0.38,
    fps: float = AUTHORED_FPS,
) -> AuthoredMotion:
    """A one-handed vault over a box (SV1, SV2): run up, one hand on the top, legs swing over,
    land beyond.

    Phases: three running strides at ``approach_speed`` (stance 0.22 s, flight 0.14 s), a longer
    takeoff stance on the foot opposite ``hand`` (heel rising), a short ballistic flight to the
    hand plant on the box top 0.12 m behind its front face, a hand-support phase in which the torso
    rolls towards the hand and the pelvis passes over the box ``pelvis_clearance`` above its top
    while the tucked legs swing over to the far side of the hand, a ballistic flight from the hand
    release to a two-footed landing 0.55 m beyond the box, absorption and standing up. The runner
    starts at the origin moving along +x.

    ``hand="right"`` is the mirror image (y -> -y) of the left-handed vault.

    Raises:
        InvalidConfig: bad dimensions or speed, or a plan the body cannot follow.
        NameNotFound: ``hand`` is neither left nor right.
    """
    params = dict(
        box_height=box_height,
        box_depth=box_depth,
        box_width=box_width,
        box_front_x=box_front_x,
        hand=hand,
        approach_speed=approach_speed,
        pelvis_clearance=pelvis_clearance,
        fps=fps,
    )
    if hand not in ("left", "right"):
        raise NameNotFound("hand", hand, ("left", "right"), "author_safety_vault")
    if not (
        0.3 <= box_height <= 0.75
        and 0.2 <= box_depth <= 0.6
        and box_width >= 0.3
        and 1.8 <= approach_speed <= 4.0
        and box_front_x >= 1.5
        and fps > 0
    ):
        raise InvalidConfig(
            f"author_safety_vault: need 0.3 <= box_height <= 0.75 m, 0.2 <= box_depth <= "
            f"0.6 m, box_width >= 0.3 m, 1.8 <= approach_speed <= 4 m/s, box_front_x >= "
            f"1.5 m, fps > 0; got {params}"
        )
    g, v = GRAVITY, approach_speed
    stance, flight, feet_y = 0.20, 0.15, 0.08
    period = stance + flight
    run_z, run_amp = 0.87, 0.02
    # Takeoff stance (right foot for a left-hand vault) starts so the hand plant lands on the box.
    x_hand = box_front_x + 0.12
    to_stance = 0.26
    x_to_ankle = x_hand - 0.95
    n_strides = max(1, int(np.floor((x_to_ankle - 0.3) / (v * period))))
    t_first = (x_to_ankle - n_strides * v * period) / v  # mid-stance time of the first stride
    mids = [t_first + k * period for k in range(n_strides)]
    t_to_start = mids[-1] + period - stance / 2
    t_to = t_to_start + to_stance
    # Strides alternate and end on the left foot; the takeoff stance is on the right foot.
    sides = ["left" if (n_strides - k) % 2 else "right" for k in range(n_strides)]

    def run_pelvis(t):
        t = np.asarray(t, float)
        z = run_z - run_amp * np.cos(2 * np.pi * (t - t_first) / period)
        return np.stack([v * t, np.zeros_like(t), z], -1)

    def run_vel(t):
        return np.array(
            [v, 0.0, run_amp * 2 * np.pi / period * np.sin(2 * np.pi * (t - t_first) / period)]
        )

    t_pre = t_first - 3 * period  # before the strides that swing the feet in at t = 0
    pelvis = PelvisTrajectory(t_pre, run_pelvis(t_pre), run_vel(t_pre), g)
    pelvis.custom(t_to_start, run_pelvis, run_pelvis(t_to_start), run_vel(t_to_start))
    # Takeoff: the pelvis dips and is launched forward, a little up and to the side away from the
    # hand; the hand is planted while the shoulder is behind it and released once it is past (arm
    # reach).
    u = 0.9 * v  # pelvis forward speed over the box, m/s
    p_to = np.array([x_to_ankle + 0.22, -0.04, 0.95])
    t_plant = t_to + (x_hand - 0.32 - p_to[0]) / u
    t_over = t_to + (box_front_x + box_depth / 2 - p_to[0]) / u
    t_release = t_to + (x_hand + 0.22 - p_to[0]) / u
    p_over = np.array([box_front_x + box_depth / 2, -0.28, box_height + pelvis_clearance])
    v_to = np.array([u, -0.5, 1.0])
    pelvis.hermite(t_to, p_to, v_to)
    pelvis.ballistic(t_plant)
    pelvis.hermite(t_over, p_over, [u, -0.3, 0.0])
    p_rel = p_over + [u * (t_release - t_over), -0.03, 0.0]
    pelvis.hermite(t_release, p_rel, [u, 0.0, 0.3])  # the arm pushes off
    z_land = 0.80
    vzr = 0.3
    t_fall = (vzr + np.sqrt(vzr**2 + 2 * g * (p_rel[2] - z_land))) / g
    t_land = t_release + t_fall
    pelvis.ballistic(t_land)
    p_land = pelvis.p
    x_feet = p_land[0] + 0.12
    t_absorb, t_up = t_land + 0.32, t_land + 0.92
    pelvis.hermite(t_absorb, [x_feet + 0.15, p_land[1], 0.70], [0, 0, 0])
    pelvis.hermite(t_up, [x_feet + 0.10, p_land[1], STAND_PELVIS_Z], [0, 0, 0])
    duration = t_up + 0.4
    if x_feet - 0.05 < box_front_x + box_depth + 0.1:
        raise InvalidConfig(
            f"author_safety_vault: the landing ({x_feet:.2f} m) falls on the box with "
            f"{params}; raise approach_speed"
        )

    box = Box.in_front(front_x=box_front_x, depth=box_depth, width=box_width, height=box_height)
    phases = (
        Phase(name="run_up", start=0.0, end=t_to_start),
        Phase(name="takeoff", start=t_to_start, end=t_to),
        Phase(name="flight", start=t_to, end=t_plant),
        Phase(name="hand_support", start=t_plant, end=t_release),
        Phase(name="flight", start=t_release, end=t_land),
        Phase(name="landing", start=t_land, end=t_absorb),
        Phase(name="stand_up", start=t_absorb, end=t_up),
        Phase(name="stand", start=t_up, end=duration),
    )
    hand_y = min(0.12, box_width / 2 - 0.08)

    def plan_with(swing: float) -> ContactPlan:
        contacts = []
        for mid, side in zip(mids, sides, strict=True):
            sgn = 1.0 if side == "left" else -1.0
            contacts.append(
                Contact(
                    effector=f"{side}_foot",
                    start=mid - stance / 2,
                    end=mid + stance / 2,
                    position=(v * mid, sgn * feet_y, 0.0),
                    heel_rise=0.45,
                    swing_height=0.15,
                )
            )
        # Two strides before the first (before t = 0), so that both feet swing in.
        for k in (1, 2):
            prev = mids[0] - k * period
            pside = sides[0] if k == 2 else ("right" if sides[0] == "left" else "left")
            contacts.append(
                Contact(
                    effector=f"{pside}_foot",
                    start=prev - stance / 2,
                    end=prev + stance / 2,
                    position=(v * prev, (1 if pside == "left" else -1) * feet_y, 0.0),
                    heel_rise=0.45,
                )
            )
        contacts.append(
            Contact(
                effector="right_foot",
                start=t_to_start,
                end=t_to,
                position=(x_to_ankle, -feet_y, 0.0),
                heel_rise=0.5,
                swing_height=0.15,
            )
        )
        for side, sgn in (("left", 1.0), ("right", -1.0)):
            t_lift = t_to if side == "right" else mids[-1] + stance / 2
            contacts.append(
                Contact(
                    effector=f"{side}_foot",
                    start=t_land,
                    end=duration,
                    position=(x_feet, p_land[1] + sgn * 0.11, 0.0),
                    swing_height=swing,
                    swing_peak=(t_over - t_lift) / (t_land - t_lift),
                    swing_side=-0.2,
                )
            )
        contacts.append(
            Contact(
                effector="left_hand",
                start=t_plant,
                end=t_release,
                position=(x_hand, hand_y, box_height),
            )
        )
        return ContactPlan(
            name="safety_vault",
            duration=duration,
            phases=phases,
            contacts=tuple(contacts),
            boxes=(box,),
            flights=((t_to, t_plant), (t_release, t_land)),
            params=params,
        )

    key = dict(
        yaw_keys=[(0.0, 0.0)],
        pitch_keys=[
            (0, 0.2),
            (t_to_start, 0.2),
            (t_to, 0.3),
            (t_plant, 0.6),
            (t_over, 0.6),
            (t_release, 0.6),
            (t_land, 0.4),
            (t_absorb, 0.5),
            (t_up, 0.05),
        ],
        roll_keys=[
            (0, 0.0),
            (t_to, -0.3),
            (t_plant, -0.95),
            (t_over, -1.0),
            (t_release, -1.0),
            (t_land, -0.3),
            (t_absorb, 0.0),
        ],
        chest_keys=[(0, 0.0), (t_plant, 0.25), (t_release, 0.1), (t_absorb, 0.15), (t_up, 0.0)],
        hand_keys={
            "left": [
                (0, (0.0, 0.05, -0.50)),
                (t_to_start, (0.15, 0.05, -0.45)),
                (t_land, (-0.15, 0.15, -0.45)),
                (t_absorb, (0.15, 0.10, -0.45)),
                (t_up, (0.03, 0.03, -0.55)),
            ],
            "right": [
                (0, (0.0, -0.05, -0.50)),
                (t_to_start, (0.0, -0.05, -0.45)),
                (t_to, (0.30, -0.10, -0.05)),
                (t_over, (0.20, -0.35, 0.05)),
                (t_land, (0.30, -0.15, -0.25)),
                (t_absorb, (0.30, -0.10, -0.35)),
                (t_up, (0.03, -0.03, -0.55)),
            ],
        },
    )
    out = author_clearing(
        plan_with,
        np.arange(0.20, 0.81, 0.05),
        pelvis,
        what=f"author_safety_vault: the legs cannot clear the box with {params}",
        fps=fps,
        source=authored_source("safety vault", __name__, params),
        **key,
    )
    if hand == "right":
        return AuthoredMotion(_mirror(out.motion), out.plan.mirrored())
    return out


def _mirror(motion: HumanMotion) -> HumanMotion:
    """Mirror about the x-z plane: y -> -y and left/right joints swapped (joint order kept)."""
    names = list(motion.joint_names)
    swap = [names.index(swap_sides(n)) for n in names]
    pos = motion.positions[:, swap] * np.array([1.0, -1.0, 1.0])
    return HumanMotion(motion.joint_names, pos, motion.fps, dict(motion.parts), motion.source)
