"""Human motions authored from contact plans (authored, not captured) for scenes no real capture
holds.

No freely licensed capture here holds a two-footed jump onto a box or a vault with a hand on the
obstacle
(see ``shared/data/cmu/README.md``), so JB1, SV1, SV2 and the jump of JCD1 are authored:

1. a :class:`ContactPlan`: when each foot and hand touches what, where, the box geometry, and which
   intervals are ballistic flight;
2. a pelvis trajectory: cubic Hermite pieces (position and velocity at knots) on the ground and in
hand
   support, and in flight the ballistic arc ``p(t) = p0 + v0 t + g t^2 / 2`` (``g = (0, 0, -9.81)``)
   whose apex the box needs: for an apex ``h`` above the takeoff height ``z0`` the takeoff speed is
   ``vz0 = sqrt(2 g (h - z0))`` and the flight time ``vz0 / g + sqrt(2 (h - z1) / g)`` for a landing
   height ``z1``; the pelvis stands in for the centre of mass;
3. end-effector targets: a foot in contact stays put (flat, or rolling about the toe joint at
push-off),
   a swinging foot follows a minimum-jerk path between contacts with a vertical bump sized to
   clear the
   box; a hand in contact stays on the surface, free hands follow keyframes relative to the
   shoulder;
4. analytic two-bone inverse kinematics for legs and arms with pole vectors (knees forward, elbows
back),
   on a skeleton with the segment lengths of a 1.7 m person (thigh and shank 0.42 m, upper arm
   0.30 m,
   forearm 0.26 m, ankle height 0.066 m).

The result is a :class:`HumanMotion` at 120 Hz whose joints are :data:`BODY_PARTS` themselves
(``parts``
is the identity), z up, metres, x forward, starting near the origin; bone lengths are constant by
construction. Its ``source`` starts with "authored, not captured".
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Literal, NamedTuple

import numpy as np

from meshmimic_envs.errors import InvalidConfig, NameNotFound
from meshmimic_envs.human.motion import BODY_PARTS, HumanMotion

GRAVITY = 9.81
"""m/s^2."""
AUTHORED_FPS = 120.0

# Segment lengths and offsets of a 1.7 m person, m (round figures after Winter's anthropometric
# tables).
THIGH = 0.42
SHANK = 0.42
ANKLE_HEIGHT = 0.066
FOOT_VEC = np.array(
    [0.13, 0.0, -0.036]
)  # ankle -> toe joint, foot frame (flat foot: toe joint 3 cm up)
HIP_OFFSET = np.array([0.0, 0.09, -0.05])  # pelvis -> left hip, pelvis frame (right: y mirrored)
SPINE_OFFSET = np.array([0.0, 0.0, 0.30])  # pelvis -> spine (chest), pelvis frame
SHOULDER_OFFSET = np.array([0.0, 0.18, 0.15])  # spine -> left shoulder, chest frame
HEAD_OFFSET = np.array([0.02, 0.0, 0.30])  # spine -> head, chest frame
UPPER_ARM = 0.30
FOREARM = 0.26
HAND_RADIUS = 0.04
"""Wrist height above a surface the hand rests on, m (the proxy's hand sphere radius)."""
STAND_PELVIS_Z = 0.94
"""Pelvis height standing, knees slightly bent, m (straight legs: 0.956)."""


@dataclass(frozen=True, kw_only=True)
class AuthoredSkeleton:
    """Segment lengths and offsets of the skeleton an authored motion is solved on (m; offsets in
    the pelvis, chest or foot frame: x forward, y left, z up; right side mirrored in y).

    The default is the 1.7 m person above; :func:`meshmimic_envs.human.splice.skeleton_of` measures
    one on a captured subject, so that an authored motion can be spliced onto that capture.
    """

    thigh: float = THIGH
    """Hip to knee, m."""
    shank: float = SHANK
    """Knee to ankle, m."""
    ankle_height: float = ANKLE_HEIGHT
    """Ankle joint above the sole of a flat foot, m."""
    foot_vec: tuple[float, float, float] = tuple(float(v) for v in FOOT_VEC)
    """Ankle to toe joint, foot frame, m."""
    hip_offset: tuple[float, float, float] = tuple(float(v) for v in HIP_OFFSET)
    """Pelvis to left hip, pelvis frame, m."""
    spine_offset: tuple[float, float, float] = tuple(float(v) for v in SPINE_OFFSET)
    """Pelvis to spine (chest), pelvis frame, m."""
    shoulder_offset: tuple[float, float, float] = tuple(float(v) for v in SHOULDER_OFFSET)
    """Spine to left shoulder, chest frame, m."""
    head_offset: tuple[float, float, float] = tuple(float(v) for v in HEAD_OFFSET)
    """Spine to head, chest frame, m."""
    upper_arm: float = UPPER_ARM
    """Shoulder to elbow, m."""
    forearm: float = FOREARM
    """Elbow to wrist, m."""
    stand_pelvis_z: float = STAND_PELVIS_Z
    """Pelvis height above the floor standing, m."""

    def __post_init__(self) -> None:
        lengths = (self.thigh, self.shank, self.upper_arm, self.forearm, self.stand_pelvis_z)
        if not all(np.isfinite(v) and v > 0 for v in lengths) or not self.ankle_height >= 0:
            raise InvalidConfig(f"AuthoredSkeleton: segment lengths must be > 0, got {self}")


DEFAULT_SKELETON = AuthoredSkeleton()
"""The 1.7 m person every authored scene motion uses unless told otherwise."""

EFFECTORS: tuple[str, ...] = ("left_foot", "right_foot", "left_hand", "right_hand")
"""End effectors a contact plan names, in the column order of :meth:`ContactPlan.contact_mask`."""


@dataclass(frozen=True, kw_only=True)
class Box:
    """An axis-aligned box obstacle standing on the ground."""

    min_corner: tuple[float, float, float]
    """Lowest corner (x, y, z), m, world."""
    max_corner: tuple[float, float, float]
    """Highest corner, m, world; ``max_corner[2]`` is the top face height."""

    @property
    def top(self) -> float:
        return float(self.max_corner[2])

    def contains(self, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Boolean mask of ``points`` (..., 3) strictly inside the box shrunk by ``margin`` m."""
        lo = np.asarray(self.min_corner) + margin
        hi = np.asarray(self.max_corner) - margin
        return np.all((points > lo) & (points < hi), axis=-1)


@dataclass(frozen=True, kw_only=True)
class Contact:
    """One end effector resting on a surface over a time interval."""

    effector: str
    """One of :data:`EFFECTORS`."""
    start: float
    """s."""
    end: float
    """s."""
    position: tuple[float, float, float]
    """Surface point under the ankle (flat foot) or the wrist (hand), m, world."""
    yaw: float = 0.0
    """Foot heading about z, rad."""
    heel_rise: float = 0.0
    """Heel lift reached at the end of the contact (rolling about the toe joint), rad."""
    heel_rise_time: float = 0.12
    """Duration of the heel rise before the contact ends, s."""
    swing_height: float = 0.08
    """Height of the foot's swing into this contact above the straight path, m."""
    swing_peak: float = 0.5
    """Fraction of the swing's duration at which its bump peaks."""
    swing_side: float = 0.0
    """Sideways (+y) bump of the swing into this contact, m."""


@dataclass(frozen=True, kw_only=True)
class Phase:
    """A named interval of the plan (stand, countermovement, push_off, flight, landing...)."""

    name: str
    start: float
    """s."""
    end: float
    """s."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", float(self.start))
        object.__setattr__(self, "end", float(self.end))


@dataclass(frozen=True, kw_only=True)
class ContactPlan:
    """What touches what, when, for an authored motion."""

    name: str
    """Plan name (e.g. ``jump_onto_box``)."""
    duration: float
    """s."""
    phases: tuple[Phase, ...]
    contacts: tuple[Contact, ...]
    boxes: tuple[Box, ...] = ()
    flights: tuple[tuple[float, float], ...] = ()
    """Intervals (s) in which the pelvis follows the ballistic arc (no contact at all)."""
    ground_z: float = 0.0
    """Floor height, m."""
    gravity: float = GRAVITY
    """m/s^2."""
    params: dict = field(default_factory=dict)
    """The authoring function's arguments."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "duration", float(self.duration))
        object.__setattr__(self, "flights", tuple((float(a), float(b)) for a, b in self.flights))
        for c in self.contacts:
            if c.effector not in EFFECTORS:
                raise NameNotFound(
                    "end effector", c.effector, EFFECTORS, f"contact plan {self.name}"
                )
            if not c.end > c.start:
                raise InvalidConfig(
                    f"contact plan {self.name}: {c.effector} contact ends at {c.end} s "
                    f"before it starts at {c.start} s"
                )

    def contacts_of(self, effector: str) -> list[Contact]:
        return sorted((c for c in self.contacts if c.effector == effector), key=lambda c: c.start)

    def contact_mask(self, times: np.ndarray) -> np.ndarray:
        """``(T, 4)`` True where each of :data:`EFFECTORS` is in contact at ``times`` (s)."""
        times = np.asarray(times)
        mask = np.zeros((len(times), len(EFFECTORS)), dtype=bool)
        for c in self.contacts:
            k = EFFECTORS.index(c.effector)
            mask[:, k] |= (times >= c.start - 1e-9) & (times <= c.end + 1e-9)
        return mask

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=1)

    @staticmethod
    def from_json(text: str) -> ContactPlan:
        """The plan written by :meth:`to_json`."""
        try:
            d = json.loads(text)
            return ContactPlan(
                name=d["name"],
                duration=d["duration"],
                ground_z=d["ground_z"],
                gravity=d["gravity"],
                params=d["params"],
                flights=tuple(tuple(f) for f in d["flights"]),
                phases=tuple(Phase(**p) for p in d["phases"]),
                contacts=tuple(
                    Contact(**{**c, "position": tuple(c["position"])}) for c in d["contacts"]
                ),
                boxes=tuple(
                    Box(min_corner=tuple(b["min_corner"]), max_corner=tuple(b["max_corner"]))
                    for b in d["boxes"]
                ),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InvalidConfig(f"not a contact plan JSON: {exc!r}") from exc

    def mirrored(self) -> ContactPlan:
        """The plan mirrored about the x-z plane (y -> -y, left <-> right)."""

        def swap(name: str) -> str:
            return name.replace("left", "@").replace("right", "left").replace("@", "right")

        contacts = tuple(
            Contact(
                effector=swap(c.effector),
                start=c.start,
                end=c.end,
                position=(c.position[0], -c.position[1], c.position[2]),
                yaw=-c.yaw,
                heel_rise=c.heel_rise,
                heel_rise_time=c.heel_rise_time,
                swing_height=c.swing_height,
                swing_peak=c.swing_peak,
                swing_side=-c.swing_side,
            )
            for c in self.contacts
        )
        boxes = tuple(
            Box(
                min_corner=(b.min_corner[0], -b.max_corner[1], b.min_corner[2]),
                max_corner=(b.max_corner[0], -b.min_corner[1], b.max_corner[2]),
            )
            for b in self.boxes
        )
        return ContactPlan(
            name=self.name,
            duration=self.duration,
            phases=self.phases,
            contacts=contacts,
            boxes=boxes,
            flights=self.flights,
            ground_z=self.ground_z,
            gravity=self.gravity,
            params=dict(self.params),
        )


class AuthoredMotion(NamedTuple):
    """An authored motion and the contact plan it was made from."""

    motion: HumanMotion
    plan: ContactPlan


# -----------------------------------------------------------------------------------------
# trajectories


class _Piecewise:
    """A C1 pelvis trajectory: Hermite pieces between knots, ballistic pieces in flight."""

    def __init__(self, t0: float, p0, v0, gravity: float = GRAVITY):
        self.segments: list[tuple[float, float, Callable[[np.ndarray], np.ndarray]]] = []
        self.t, self.p, self.v = t0, np.asarray(p0, float), np.asarray(v0, float)
        self.g = np.array([0.0, 0.0, -gravity])

    def hermite(self, t1: float, p1, v1) -> None:
        from scipy.interpolate import CubicHermiteSpline  # 0.5 s to import: only when authoring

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


def _min_jerk(tau: np.ndarray) -> np.ndarray:
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10 - 15 * tau + 6 * tau**2)


def _rot_z(a: np.ndarray) -> np.ndarray:
    c, s, z, o = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack(
        [np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2
    )


def _rot_y(a: np.ndarray) -> np.ndarray:
    c, s, z, o = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack(
        [np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2
    )


def _rot_x(a: np.ndarray) -> np.ndarray:
    c, s, z, o = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack(
        [np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2
    )


def _keyframes(times: np.ndarray, keys: Sequence[tuple[float, object]]) -> np.ndarray:
    """Shape-preserving (PCHIP) interpolation of ``(t, value)`` keys at ``times``, held outside."""
    from scipy.interpolate import PchipInterpolator

    kt = np.array([k[0] for k in keys], float)
    kv = np.array([np.asarray(k[1], float) for k in keys])
    if len(kt) == 1:
        return np.repeat(kv[:1], len(times), axis=0)
    return PchipInterpolator(kt, kv, axis=0, extrapolate=False)(np.clip(times, kt[0], kt[-1]))


# -----------------------------------------------------------------------------------------
# kinematics


def two_bone_ik(
    root: np.ndarray, target: np.ndarray, l1: float, l2: float, pole: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Analytic two-bone IK: ``(mid, end)`` joints, each ``(T, 3)``, for a chain ``root -l1- mid
    -l2- end``.

    With ``d = |target - root|`` clamped to ``[|l1 - l2|, l1 + l2]`` (times 1 -/+ 1e-6), ``u`` the
    unit
    vector to the target and ``w`` the unit component of ``pole`` normal to ``u``, the law of
    cosines gives
    ``mid = root + a u + b w`` with ``a = (l1^2 - l2^2 + d^2) / (2 d)``, ``b = sqrt(l1^2 - a^2)``,
    and
    ``end = root + d u``: bone lengths are exact, the end misses the target only when out of reach.
    """
    diff = target - root
    dist = np.linalg.norm(diff, axis=-1, keepdims=True)
    u = diff / np.maximum(dist, 1e-12)
    d = np.clip(dist, abs(l1 - l2) + 1e-6, (l1 + l2) * (1 - 1e-6))
    w = pole - np.sum(pole * u, axis=-1, keepdims=True) * u
    w = w / np.maximum(np.linalg.norm(w, axis=-1, keepdims=True), 1e-12)
    a = (l1**2 - l2**2 + d**2) / (2 * d)
    b = np.sqrt(np.maximum(l1**2 - a**2, 0.0))
    return root + a * u + b * w, root + d * u


@dataclass
class _Targets:
    """Everything the IK needs, per frame."""

    times: np.ndarray  # (T,)
    pelvis: np.ndarray  # (T, 3)
    yaw: np.ndarray  # (T,)
    pitch: np.ndarray  # (T,) pelvis forward lean, rad
    roll: np.ndarray  # (T,) pelvis roll, rad (> 0 leans right)
    chest_pitch: np.ndarray  # (T,) extra lean of the chest over the pelvis
    ankles: dict[str, np.ndarray]  # side -> (T, 3)
    foot_pitch: dict[str, np.ndarray]  # side -> (T,) heel-up angle, rad
    foot_yaw: dict[str, np.ndarray]
    hands: dict[str, np.ndarray]  # side -> (T, 3) wrist targets, world


def _solve(
    tg: _Targets, sk: AuthoredSkeleton = DEFAULT_SKELETON
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Joint positions ``(T, 17, 3)`` in BODY_PARTS order, and per-effector target misses (T,) m."""
    r_pelvis = _rot_z(tg.yaw) @ _rot_y(tg.pitch) @ _rot_x(tg.roll)
    r_chest = r_pelvis @ _rot_y(tg.chest_pitch)
    fwd = np.stack([np.cos(tg.yaw), np.sin(tg.yaw), np.zeros_like(tg.yaw)], -1)
    left = np.stack([-np.sin(tg.yaw), np.cos(tg.yaw), np.zeros_like(tg.yaw)], -1)
    up = np.array([0.0, 0.0, 1.0])
    j = {"pelvis": tg.pelvis}
    j["spine"] = tg.pelvis + r_pelvis @ np.asarray(sk.spine_offset)
    j["head"] = j["spine"] + r_chest @ np.asarray(sk.head_offset)
    miss = {}
    for side, sgn in (("left", 1.0), ("right", -1.0)):
        flip = np.array([1.0, sgn, 1.0])
        j[f"{side}_hip"] = tg.pelvis + r_pelvis @ (np.asarray(sk.hip_offset) * flip)
        # Pole vectors turn with the limb in the sagittal plane: for a unit hip -> ankle direction
        # u = a fwd + b up the knee points along -b fwd + a up (forward when the foot is below,
        # up when it is in front, down when it is behind); elbows point the opposite way.
        u = tg.ankles[side] - j[f"{side}_hip"]
        u = u / np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), 1e-9)
        a, b = np.sum(u * fwd, -1, keepdims=True), u[:, 2:3]
        knee_pole = -b * fwd + a * up + 0.1 * sgn * left
        knee, ankle = two_bone_ik(j[f"{side}_hip"], tg.ankles[side], sk.thigh, sk.shank, knee_pole)
        j[f"{side}_knee"], j[f"{side}_ankle"] = knee, ankle
        r_foot = _rot_z(tg.foot_yaw[side]) @ _rot_y(tg.foot_pitch[side])
        j[f"{side}_toe"] = ankle + r_foot @ np.asarray(sk.foot_vec)
        miss[f"{side}_foot"] = np.linalg.norm(ankle - tg.ankles[side], axis=-1)
        j[f"{side}_shoulder"] = j["spine"] + r_chest @ (np.asarray(sk.shoulder_offset) * flip)
        u = tg.hands[side] - j[f"{side}_shoulder"]
        u = u / np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), 1e-9)
        a, b = np.sum(u * fwd, -1, keepdims=True), u[:, 2:3]
        pole = b * fwd - a * up + 0.4 * sgn * left
        elbow, wrist = two_bone_ik(
            j[f"{side}_shoulder"], tg.hands[side], sk.upper_arm, sk.forearm, pole
        )
        j[f"{side}_elbow"], j[f"{side}_hand"] = elbow, wrist
        miss[f"{side}_hand"] = np.linalg.norm(wrist - tg.hands[side], axis=-1)
    return np.stack([j[p] for p in BODY_PARTS], axis=1), miss


def _foot_targets(
    plan: ContactPlan,
    side: str,
    times: np.ndarray,
    pelvis: _Piecewise,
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
            beta = c.heel_rise * _min_jerk((t - (c.end - c.heel_rise_time)) / c.heel_rise_time)
        foot_vec = np.asarray(sk.foot_vec)
        toe = np.asarray(c.position) + _rot_z(np.array(c.yaw)) @ foot_vec + [0, 0, sk.ankle_height]
        r = _rot_z(np.full_like(t, c.yaw)) @ _rot_y(beta)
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
                s = _min_jerk(tau)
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


def _hand_targets(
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
        w = _min_jerk(w)
        out = out * (1 - w[:, None]) + on * w[:, None]
    return out


def _build(
    plan: ContactPlan,
    pelvis: _Piecewise,
    *,
    yaw_keys,
    pitch_keys,
    roll_keys,
    chest_keys,
    hand_keys: dict[str, Sequence[tuple[float, object]]],
    fps: float,
    source: str,
    max_miss: float = 0.002,
    skeleton: AuthoredSkeleton = DEFAULT_SKELETON,
) -> AuthoredMotion:
    n = int(round(plan.duration * fps)) + 1
    times = np.arange(n) / fps
    ankles, fpitch, fyaw, hands = {}, {}, {}, {}
    p = pelvis(times)
    yaw = _keyframes(times, yaw_keys)
    for side in ("left", "right"):
        ankles[side], fpitch[side], fyaw[side] = _foot_targets(plan, side, times, pelvis, skeleton)
    fwd = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], -1)
    left = np.stack([-np.sin(yaw), np.cos(yaw), np.zeros_like(yaw)], -1)
    tg = _Targets(
        times,
        p,
        yaw,
        _keyframes(times, pitch_keys),
        _keyframes(times, roll_keys),
        _keyframes(times, chest_keys),
        ankles,
        fpitch,
        fyaw,
        hands,
    )
    # Free hands are keyed relative to the shoulder in the heading frame (fwd, left, up).
    pos0, _ = _solve(_Targets(**{**tg.__dict__, "hands": {"left": p, "right": p}}), skeleton)
    for side in ("left", "right"):
        shoulder = pos0[:, BODY_PARTS.index(f"{side}_shoulder")]
        keys = list(hand_keys[side])
        for c in plan.contacts_of(f"{side}_hand"):
            # Key the free hand at the contact point at its ends, so it arrives and leaves smoothly.
            keys = [k for k in keys if not c.start - 0.1 <= k[0] <= c.end + 0.1]
            for t_c in (c.start, c.end):
                f = int(np.clip(round(t_c * fps), 0, n - 1))
                d = np.asarray(c.position) + [0.0, 0.0, HAND_RADIUS] - shoulder[f]
                keys.append((t_c, (d @ fwd[f], d @ left[f], d[2])))
        rel = _keyframes(times, sorted(keys, key=lambda k: k[0]))
        free = (
            shoulder + rel[:, :1] * fwd + rel[:, 1:2] * left + rel[:, 2:3] * np.array([0, 0, 1.0])
        )
        hands[side] = _hand_targets(plan, side, times, free)
    positions, miss = _solve(tg, skeleton)
    mask = plan.contact_mask(times)
    for k, eff in enumerate(EFFECTORS):
        worst = float(miss[eff][mask[:, k]].max(initial=0.0))
        if worst > max_miss:
            t_bad = times[mask[:, k]][int(np.argmax(miss[eff][mask[:, k]]))]
            raise InvalidConfig(
                f"authored {plan.name}: the {eff} cannot reach its contact point "
                f"(misses it by {worst * 100:.1f} cm at t = {t_bad:.3f} s): change the "
                "plan's positions or the pelvis path"
            )
    motion = HumanMotion(BODY_PARTS, positions, fps, {p_: p_ for p_ in BODY_PARTS}, source=source)
    return AuthoredMotion(motion, plan)


def _check_clearance(motion: HumanMotion, plan: ContactPlan, margin: float = 0.005) -> float:
    """Deepest penetration (m, >= 0) of body proxy points into the plan's boxes.

    Points count from ``margin`` outside the box (feet: from its faces, as they land on it). Hands
    may touch, and so
    may the feet and the supporting forearm while the plan has them in contact.
    """
    from meshmimic_envs.human.surface import SURFACE_BONES, body_surface_points

    pts, _, ids = body_surface_points(motion, None, 24)
    times = np.arange(motion.num_frames) / motion.fps
    mask = plan.contact_mask(times)
    skip = np.zeros((len(times), len(ids)), dtype=bool)
    for k, eff in enumerate(EFFECTORS):
        bone = np.isin(ids, [SURFACE_BONES.index(eff)])
        skip |= (mask[:, k, None] | eff.endswith("hand")) & bone[None]
        if eff.endswith(
            "hand"
        ):  # the forearm ends in the wrist resting on (or nearing) the surface
            near = mask[:, k] | plan.contact_mask(times + 0.15)[:, k]
            near |= plan.contact_mask(times - 0.15)[:, k]
            forearm = SURFACE_BONES.index(eff.replace("hand", "forearm"))
            skip |= near[:, None] & (ids == forearm)[None]
    feet = np.isin(ids, [SURFACE_BONES.index("left_foot"), SURFACE_BONES.index("right_foot")])
    depth = 0.0
    for box in plan.boxes:
        lo, hi = np.asarray(box.min_corner), np.asarray(box.max_corner)
        inside = (
            np.min(np.minimum(pts - lo, hi - pts), axis=-1) + np.where(feet, 0.0, margin)[None]
        )  # > 0 inside
        inside[skip] = -1.0
        depth = max(depth, float(inside.max(initial=-1.0)))
    return max(depth, 0.0)


def _source(name: str, params: dict) -> str:
    args = ", ".join(f"{k}={v}" for k, v in params.items())
    module = "meshmimic_envs.human.authored"
    return f"authored, not captured: {name} from a contact plan ({module}; {args})"


# ----------------------------------------------------------------------------------------- jump
# onto a box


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
        or the
            feet unable to clear the box front edge).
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

    pelvis = _Piecewise(0.0, [0.0, y_pel, sk.stand_pelvis_z], [0, 0, 0], g)
    pelvis.hermite(t_cm, [0.0, y_pel, sk.stand_pelvis_z], [0, 0, 0])
    pelvis.hermite(t_crouch, [-0.05, y_pel, 0.62 + dz], [0, 0, 0])
    pelvis.hermite(t_to, [x_to, y_pel, z_to], [vx, 0.0, vz0])
    pelvis.ballistic(t_land)
    pelvis.hermite(t_absorb, [x_land + 0.12, y_pel, z_land - 0.22], [0, 0, 0])
    pelvis.hermite(
        t_up, [x_land + stand_offset[0], y_pel, box_height + sk.stand_pelvis_z], [0, 0, 0]
    )

    box = Box(
        min_corner=(box_front_x, -box_width / 2, 0.0),
        max_corner=(box_front_x + box_depth, box_width / 2, box_height),
    )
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
    for swing in np.arange(0.15, 0.61, 0.05):
        plan = plan_with(float(swing))
        out = _build(
            plan,
            pelvis,
            fps=fps,
            source=_source("jump onto a box", params),
            skeleton=sk,
            **key,
        )
        if _check_clearance(out.motion, plan) == 0.0:
            return out
    raise InvalidConfig(f"author_jump_onto_box: the feet cannot clear the box edge with {params}")


# ----------------------------------------------------------------------------------------- safety
# vault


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
    takeoff
    stance on the foot opposite ``hand`` (heel rising), a short ballistic flight to the hand plant
    on the
    box top 0.12 m behind its front face, a hand-support phase in which the torso rolls towards
    the hand and
    the pelvis passes over the box ``pelvis_clearance`` above its top while the tucked legs swing
    over to the
    far side of the hand, a ballistic flight from the hand release to a two-footed landing 0.55 m
    beyond
    the box, absorption and standing up. The runner starts at the origin moving along +x.

    ``hand="right"`` is the mirror image (y -> -y) of the left-handed vault.

    Raises:
        InvalidConfig: bad dimensions or speed, or a plan the body cannot follow.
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
    # Takeoff stance (right foot for a left-hand vault) starts so that the hand plant lands on the
    # box.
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
    pelvis = _Piecewise(t_pre, run_pelvis(t_pre), run_vel(t_pre), g)
    pelvis.custom(t_to_start, run_pelvis, run_pelvis(t_to_start), run_vel(t_to_start))
    # Takeoff: the pelvis dips and is launched forward, a little up and to the side away from the
    # hand;
    # the hand is planted while the shoulder is behind it and released once it is past (arm reach).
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

    box = Box(
        min_corner=(box_front_x, -box_width / 2, 0.0),
        max_corner=(box_front_x + box_depth, box_width / 2, box_height),
    )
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
    for swing in np.arange(0.20, 0.81, 0.05):
        plan = plan_with(float(swing))
        out = _build(plan, pelvis, fps=fps, source=_source("safety vault", params), **key)
        if _check_clearance(out.motion, plan) == 0.0:
            break
    else:
        raise InvalidConfig(f"author_safety_vault: the legs cannot clear the box with {params}")
    if hand == "right":
        return AuthoredMotion(_mirror(out.motion), out.plan.mirrored())
    return out


def _mirror(motion: HumanMotion) -> HumanMotion:
    """Mirror about the x-z plane: y -> -y and left/right joints swapped (joint order kept)."""
    names = list(motion.joint_names)
    swap = [
        names.index(n.replace("left", "@").replace("right", "left").replace("@", "right"))
        for n in names
    ]
    pos = motion.positions[:, swap] * np.array([1.0, -1.0, 1.0])
    return HumanMotion(motion.joint_names, pos, motion.fps, dict(motion.parts), motion.source)


AUTHORED_SCENE_MOTIONS: dict[str, Callable[[], AuthoredMotion]] = {
    "JB1": lambda: author_jump_onto_box(box_height=0.4),
    "JCD1_jump": lambda: author_jump_onto_box(box_height=0.2),
    "SV1": lambda: author_safety_vault(box_height=0.55, hand="left", approach_speed=2.5),
    "SV2": lambda: author_safety_vault(
        box_height=0.6, hand="right", approach_speed=2.8, box_depth=0.3
    ),
}
"""Scene -> the authored motion it uses (SV2: a higher, shallower box, a faster run-up,
mirrored). ``JCD1_jump`` is the default-skeleton jump onto a 0.2 m box; the JCD1 scene authors its
jump on the captured subject instead (:func:`meshmimic_envs.human.splice.prepend_jump_onto_box`)."""


def authored_motion(scene: str) -> AuthoredMotion:
    """The authored motion of ``scene`` (one of :data:`AUTHORED_SCENE_MOTIONS`)."""
    try:
        return AUTHORED_SCENE_MOTIONS[scene]()
    except KeyError:
        raise NameNotFound("authored scene motion", scene, AUTHORED_SCENE_MOTIONS) from None
