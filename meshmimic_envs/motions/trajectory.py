"""Trajectories of authored motions: the pelvis path, minimum-jerk ramps and keyframed angles.

The pelvis follows cubic Hermite pieces between knots (position and velocity) and, in flight, the
ballistic arc ``p(t) = p0 + v0 t + g t^2 / 2`` with ``g = (0, 0, -9.81)`` m/s^2; the pieces join
with C1 continuity. Torso angles and free-hand offsets are keyframed (PCHIP, shape preserving).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from scipy.interpolate import CubicHermiteSpline, PchipInterpolator

from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.motions.ik import rot_y, rot_z
from meshmimic_envs.motions.plan import GRAVITY, Contact, ContactPlan
from meshmimic_envs.motions.skeleton import DEFAULT_SKELETON, HAND_RADIUS, AuthoredSkeleton


class PelvisTrajectory:
    """A C1 pelvis trajectory: Hermite pieces between knots, ballistic pieces in flight."""

    def __init__(self, t0: float, p0, v0, gravity: float = GRAVITY):
        self.segments: list[tuple[float, float, Callable[[np.ndarray], np.ndarray]]] = []
        self.t, self.p, self.v = t0, np.asarray(p0, float), np.asarray(v0, float)
        self.g = np.array([0.0, 0.0, -gravity])

    def hermite(self, t1: float, p1, v1) -> None:
        p1, v1 = np.asarray(p1, float), np.asarray(v1, float)
        spline = CubicHermiteSpline([self.t, t1], np.stack([self.p, p1]), np.stack([self.v, v1]))
        self.segments.append((self.t, t1, spline))
        self.t, self.p, self.v = t1, p1, v1

    def ballistic(self, t1: float) -> None:
        t0, p0, v0, g = self.t, self.p.copy(), self.v.copy(), self.g

        def arc(t, t0=t0, p0=p0, v0=v0):
            dt = (np.asarray(t) - t0)[..., None]
            return p0 + v0 * dt + 0.5 * g * dt**2

        self.segments.append((t0, t1, arc))
        dt = t1 - t0
        self.t, self.p, self.v = t1, p0 + v0 * dt + 0.5 * g * dt**2, v0 + g * dt

    def custom(self, t1: float, fn: Callable[[np.ndarray], np.ndarray], p1, v1) -> None:
        self.segments.append((self.t, t1, fn))
        self.t, self.p, self.v = t1, np.asarray(p1, float), np.asarray(v1, float)

    def velocity(self, t: float, h: float = 1e-5) -> np.ndarray:
        """``(3,)`` velocity at ``t`` by central differences (one-sided at the ends), m/s."""
        lo, hi = self.segments[0][0], self.segments[-1][1]
        a, b = max(t - h, lo), min(t + h, hi)
        p = self(np.array([a, b]))
        return (p[1] - p[0]) / (b - a)

    def __call__(self, times: np.ndarray) -> np.ndarray:
        out = np.repeat(self.p[None], len(times), axis=0)  # after the last knot: hold
        for t0, t1, fn in self.segments:
            sel = (times >= t0 - 1e-12) & (times <= t1 + 1e-12)
            if np.any(sel):
                out[sel] = fn(times[sel])
        return out


def min_jerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk ramp ``10 tau^3 - 15 tau^4 + 6 tau^5`` of ``tau`` clipped to [0, 1] (zero
    velocity and acceleration at both ends)."""
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10 - 15 * tau + 6 * tau**2)


def keyframes(times: np.ndarray, keys: Sequence[tuple[float, object]]) -> np.ndarray:
    """Shape-preserving (PCHIP) interpolation of ``(t, value)`` keys at ``times``, held outside."""
    kt = np.array([k[0] for k in keys], float)
    kv = np.array([np.asarray(k[1], float) for k in keys])
    if len(kt) == 1:
        return np.repeat(kv[:1], len(times), axis=0)
    return PchipInterpolator(kt, kv, axis=0, extrapolate=False)(np.clip(times, kt[0], kt[-1]))


def foot_targets(
    plan: ContactPlan,
    side: str,
    times: np.ndarray,
    pelvis: PelvisTrajectory,
    sk: AuthoredSkeleton = DEFAULT_SKELETON,
):
    """Ankle targets (T, 3), heel-up angles (T,) and yaws (T,) of one foot from the plan's contacts.

    A swing between two contacts moves the ankle relative to the pelvis, ``ankle = pelvis + r(t)``,
    with ``r`` a minimum-jerk path from where the foot left the first contact to where it meets the
    next: at liftoff ``r' = 0`` (the foot leaves with the body, as a straight leg must); over the
    last 0.15 s a cubic term makes ``r'`` cancel the pelvis' horizontal velocity at touchdown (the
    foot lands without sliding, moving down with the body). A bump ``sin(pi tau^k)`` (``tau`` the
    swing's time fraction, ``k = log 0.5 / log swing_peak``) scaled by ``swing_height`` upwards and
    ``swing_side`` sideways is added. Relative to the pelvis a long swing stays in reach.
    """
    contacts = plan.contacts_of(f"{side}_foot")
    if not contacts:
        raise InvalidConfig(f"contact plan {plan.name}: the {side} foot never touches anything")
    ankle = np.zeros((len(times), 3))
    pitch = np.zeros(len(times))
    yaw = np.zeros(len(times))

    def pose(c: Contact, t: np.ndarray):
        beta = np.zeros_like(t)
        if c.heel_rise:
            beta = c.heel_rise * min_jerk((t - (c.end - c.heel_rise_time)) / c.heel_rise_time)
        foot_vec = np.asarray(sk.foot_vec)
        toe = np.asarray(c.position) + rot_z(np.array(c.yaw)) @ foot_vec + [0, 0, sk.ankle_height]
        r = rot_z(np.full_like(t, c.yaw)) @ rot_y(beta)
        return toe - r @ foot_vec, beta

    for k, c in enumerate(contacts):
        sel = (times >= c.start - 1e-12) & (times <= c.end + 1e-12)
        if k == 0:
            sel |= times < c.start
        if k == len(contacts) - 1:
            sel |= times > c.end
        ankle[sel], pitch[sel] = pose(c, times[sel])
        yaw[sel] = c.yaw
        if k + 1 < len(contacts):
            nxt = contacts[k + 1]
            sw = (times > c.end) & (times < nxt.start)
            if np.any(sw):
                dur = nxt.start - c.end
                tau = (times[sw] - c.end) / dur
                s = min_jerk(tau)
                a0, b0 = pose(c, np.array([c.end]))
                a1, _ = pose(nxt, np.array([nxt.start]))
                r0 = a0[0] - pelvis(np.array([c.end]))[0]
                r1 = a1[0] - pelvis(np.array([nxt.start]))[0]
                # Minimum-jerk from r0 to r1 (r' = 0 at both ends: the foot leaves with the body),
                # plus a term over the last `win` s that cancels the pelvis' horizontal velocity at
                # touchdown (the foot lands without sliding): (q^3 - q^2) win d1, C1 at its start.
                r = r0 + s[:, None] * (r1 - r0)
                win = min(0.15, 0.5 * dur)
                q = np.clip((times[sw] - (nxt.start - win)) / win, 0.0, 1.0)[:, None]
                d1 = -pelvis.velocity(nxt.start) * [1.0, 1.0, 0.0]
                r = r + (q**3 - q**2) * win * d1
                ankle[sw] = pelvis(times[sw]) + r
                bump = np.sin(np.pi * tau ** (np.log(0.5) / np.log(nxt.swing_peak)))
                ankle[sw, 2] += nxt.swing_height * bump
                ankle[sw, 1] += nxt.swing_side * bump
                pitch[sw] = b0[0] * (1 - s)
                yaw[sw] = c.yaw + s * (nxt.yaw - c.yaw)
    return ankle, pitch, yaw


def hand_targets(
    plan: ContactPlan, side: str, times: np.ndarray, free: np.ndarray, blend: float = 0.15
) -> np.ndarray:
    """Wrist targets: ``free`` (T, 3) outside contacts, blended over ``blend`` s into each
    contact."""
    out = free.copy()
    for c in plan.contacts_of(f"{side}_hand"):
        on = np.asarray(c.position) + [0.0, 0.0, HAND_RADIUS]
        w = np.clip(
            np.minimum((times - (c.start - blend)) / blend, ((c.end + blend) - times) / blend),
            0.0,
            1.0,
        )
        w = min_jerk(w)
        out = out * (1 - w[:, None]) + on * w[:, None]
    return out
