"""Contact plans: which end effector touches what, when, and where the pelvis flies.

A :class:`ContactPlan` is the input of every authored motion (:mod:`meshmimic_envs.motions.jump`,
:mod:`meshmimic_envs.motions.vault`): its named phases, the :class:`Contact` of each foot and hand,
the :class:`Box` obstacles and the ballistic flight intervals. It is data (``to_json`` /
``from_json``), and a scene card records it.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import NamedTuple

import numpy as np

from meshmimic_envs.errors import InvalidConfig, NameNotFound
from meshmimic_envs.human.motion import HumanMotion

GRAVITY = 9.81
"""m/s^2."""


def swap_sides(name: str) -> str:
    """``name`` with ``left`` and ``right`` exchanged (mirroring about the x-z plane)."""
    return name.replace("left", "@").replace("right", "left").replace("@", "right")


EFFECTORS: tuple[str, ...] = ("left_foot", "right_foot", "left_hand", "right_hand")
"""End effectors a contact plan names, in the column order of :meth:`ContactPlan.contact_mask`."""


@dataclass(frozen=True, kw_only=True)
class Box:
    """An axis-aligned box obstacle standing on the ground."""

    min_corner: tuple[float, float, float]
    """Lowest corner (x, y, z), m, world."""
    max_corner: tuple[float, float, float]
    """Highest corner, m, world; ``max_corner[2]`` is the top face height."""

    @staticmethod
    def in_front(*, front_x: float, depth: float, width: float, height: float) -> Box:
        """A box on the ground (z = 0) whose front face is at ``x = front_x``, centred on y = 0
        (m)."""
        return Box(
            min_corner=(front_x, -width / 2, 0.0),
            max_corner=(front_x + depth, width / 2, height),
        )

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

        contacts = tuple(
            Contact(
                effector=swap_sides(c.effector),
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
