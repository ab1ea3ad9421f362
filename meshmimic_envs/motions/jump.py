"""A standing two-footed jump onto a box, authored from a contact plan (JB1, JCD1's jump).

The pelvis crouches, takes off and follows the ballistic arc to an apex the box needs: for an apex
``h`` above the takeoff height ``z0`` the takeoff speed is ``vz0 = sqrt(2 g (h - z0))`` and the
flight time ``vz0 / g + sqrt(2 (h - z1) / g)`` for a landing height ``z1`` (the pelvis stands in
for the centre of mass). See docs/human.md, "Authored motions".
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np

from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.motions.author import (
    AUTHORED_FPS,
    author_clearing,
    authored_source,
)
from meshmimic_envs.motions.plan import GRAVITY, AuthoredMotion, Box, Contact, ContactPlan, Phase
from meshmimic_envs.motions.skeleton import DEFAULT_SKELETON, STAND_PELVIS_Z, AuthoredSkeleton
from meshmimic_envs.motions.trajectory import PelvisTrajectory


def author_jump_onto_box(
    box_height: float = 0.4,
    *,
    box_front_x: float = 0.55,
    box_depth: float = 0.6,
    box_width: float = 1.0,
    apex_above_landing: float = 0.08,
    fps: float = AUTHORED_FPS,
    skeleton: AuthoredSkeleton | None = None,
    landing_depth: float = 0.28,
    feet: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None,
    stand_offset: tuple[float, float] = (0.08, 0.0),
    landing_reach: float = 1.0,
    landing_lean: float = 1.0,
) -> AuthoredMotion:
    """A standing two-footed jump onto a box (JB1: 0.4 m; JCD1's first part onto the capture's low
    box).

    Phases: stand 0.6 s, countermovement to a crouch (pelvis 0.62 m) 0.6 s, push-off 0.28 s with the
    heels rising, ballistic flight to an apex ``apex_above_landing`` above the landing pelvis height
    (``box_height + 0.90``), landing flat on the box top ``landing_depth`` beyond its front face,
    absorption (pelvis down 0.22 m) 0.3 s, standing up 0.6 s, stand 0.5 s. The feet start at x = 0,
    y = +/-0.11. Pelvis heights are those of the default skeleton shifted by the difference of the
    standing pelvis heights.

    Args:
        box_height: m. box_front_x: x of the box's front face, m. box_depth, box_width: m.
        apex_above_landing: pelvis apex above its landing height, m. fps: output frame rate, Hz.
        skeleton: segment lengths (default :data:`DEFAULT_SKELETON`).
        landing_depth: distance of the landing feet's centre beyond the box front face, m.
        feet: ``(dx, dy, yaw)`` of the left and right foot (m, m, rad) from the feet's centre, at
            takeoff and landing (default ``(0, +/-0.11, 0)``).
        stand_offset: final standing pelvis ``(x, y)`` from the landing feet's centre, m.
        landing_reach: factor on how far forward of the shoulders the hands are at landing and
            absorption (1: 0.40 and 0.35 m; less for an obstacle in front of the landing).
        landing_lean: factor on the forward lean of pelvis and chest at landing and absorption
            (1: 0.35 and 0.55 + 0.15 rad).

    Raises:
        InvalidConfig: bad dimensions, or a plan the body cannot follow (a contact out of reach,
            or the feet unable to clear the box front edge).
    """
    params = dict(
        box_height=box_height,
        box_front_x=box_front_x,
        box_depth=box_depth,
        box_width=box_width,
        apex_above_landing=apex_above_landing,
        fps=fps,
    )
    # Only non-default extras enter ``params``, so the JB1 plan and source stay as they were.
    if skeleton is not None:
        params["skeleton"] = asdict(skeleton)
    if landing_depth != 0.28:
        params["landing_depth"] = landing_depth
    if feet is not None:
        params["feet"] = [list(map(float, f)) for f in feet]
    if tuple(stand_offset) != (0.08, 0.0):
        params["stand_offset"] = list(map(float, stand_offset))
    if landing_reach != 1.0:
        params["landing_reach"] = landing_reach
    if landing_lean != 1.0:
        params["landing_lean"] = landing_lean
    if not (
        0.0 < box_height <= 0.8
        and box_depth >= 0.4
        and box_width >= 0.4
        and box_front_x >= 0.3
        and apex_above_landing > 0
        and fps > 0
        and 0.1 <= landing_depth <= box_depth - 0.1
    ):
        raise InvalidConfig(
            f"author_jump_onto_box: need 0 < box_height <= 0.8 m, box_depth and box_width "
            f">= 0.4 m, box_front_x >= 0.3 m, apex_above_landing > 0, fps > 0, 0.1 m <= "
            f"landing_depth <= box_depth - 0.1 m; got {params}"
        )
    sk = DEFAULT_SKELETON if skeleton is None else skeleton
    dz = sk.stand_pelvis_z - STAND_PELVIS_Z
    g = GRAVITY
    feet_y = 0.11
    foot_offsets = feet if feet is not None else ((0.0, feet_y, 0.0), (0.0, -feet_y, 0.0))
    y_pel = float(stand_offset[1])
    t_cm, t_crouch, t_push = 0.6, 1.2, 0.28
    t_to = t_crouch + t_push
    z_to, x_to = 0.97 + dz, 0.12
    x_land = box_front_x + landing_depth
    z_land = box_height + 0.90 + dz
    p_land = np.array([x_land - 0.05, y_pel, z_land])
    apex = z_land + apex_above_landing
    vz0 = np.sqrt(2 * g * (apex - z_to))
    t_flight = vz0 / g + np.sqrt(2 * (apex - z_land) / g)
    vx = (p_land[0] - x_to) / t_flight
    t_land = t_to + t_flight
    t_absorb, t_up = t_land + 0.30, t_land + 0.90
    duration = t_up + 0.5

    pelvis = PelvisTrajectory(0.0, [0.0, y_pel, sk.stand_pelvis_z], [0, 0, 0], g)
    pelvis.hermite(t_cm, [0.0, y_pel, sk.stand_pelvis_z], [0, 0, 0])
    pelvis.hermite(t_crouch, [-0.05, y_pel, 0.62 + dz], [0, 0, 0])
    pelvis.hermite(t_to, [x_to, y_pel, z_to], [vx, 0.0, vz0])
    pelvis.ballistic(t_land)
    pelvis.hermite(t_absorb, [x_land + 0.12, y_pel, z_land - 0.22], [0, 0, 0])
    pelvis.hermite(
        t_up, [x_land + stand_offset[0], y_pel, box_height + sk.stand_pelvis_z], [0, 0, 0]
    )

    box = Box.in_front(front_x=box_front_x, depth=box_depth, width=box_width, height=box_height)
    phases = (
        Phase(name="stand", start=0.0, end=t_cm),
        Phase(name="countermovement", start=t_cm, end=t_crouch),
        Phase(name="push_off", start=t_crouch, end=t_to),
        Phase(name="flight", start=t_to, end=t_land),
        Phase(name="landing", start=t_land, end=t_absorb),
        Phase(name="stand_up", start=t_absorb, end=t_up),
        Phase(name="stand_on_box", start=t_up, end=duration),
    )

    def plan_with(swing: float) -> ContactPlan:
        contacts = []
        for side, (dx, dy, yaw) in zip(("left", "right"), foot_offsets, strict=True):
            contacts.append(
                Contact(
                    effector=f"{side}_foot",
                    start=0.0,
                    end=t_to,
                    position=(dx, dy, 0.0),
                    yaw=yaw,
                    heel_rise=0.5,
                )
            )
            contacts.append(
                Contact(
                    effector=f"{side}_foot",
                    start=t_land,
                    end=duration,
                    position=(x_land + dx, dy, box_height),
                    yaw=yaw,
                    swing_height=swing,
                )
            )
        return ContactPlan(
            name="jump_onto_box",
            duration=duration,
            phases=phases,
            contacts=tuple(contacts),
            boxes=(box,),
            flights=((t_to, t_land),),
            params=params,
        )

    key = dict(
        yaw_keys=[(0.0, 0.0)],
        pitch_keys=[
            (0, 0.05),
            (t_cm, 0.05),
            (t_crouch, 0.55),
            (t_to, 0.15),
            (t_to + 0.5 * t_flight, 0.3),
            (t_land, 0.35 * landing_lean),
            (t_absorb, 0.55 * landing_lean),
            (t_up, 0.05),
        ],
        roll_keys=[(0.0, 0.0)],
        chest_keys=[
            (0, 0.0),
            (t_crouch, 0.2),
            (t_to, 0.0),
            (t_absorb, 0.15 * landing_lean),
            (t_up, 0.0),
        ],
        hand_keys={
            side: [
                (0, (0.03, sgn * 0.03, -0.55)),
                (t_cm, (0.03, sgn * 0.03, -0.55)),
                (t_crouch, (-0.35, sgn * 0.06, -0.40)),
                (t_to, (0.40, sgn * 0.06, 0.05)),
                (t_land, (0.40 * landing_reach, sgn * 0.10, -0.22)),
                (t_absorb, (0.35 * landing_reach, sgn * 0.10, -0.35)),
                (t_up, (0.03, sgn * 0.03, -0.55)),
            ]
            for side, sgn in (("left", 1.0), ("right", -1.0))
        },
    )
    return author_clearing(
        plan_with,
        np.arange(0.15, 0.61, 0.05),
        pelvis,
        what=f"author_jump_onto_box: the feet cannot clear the box edge with {params}",
        fps=fps,
        source=authored_source("jump onto a box", __name__, params),
        skeleton=sk,
        **key,
    )
