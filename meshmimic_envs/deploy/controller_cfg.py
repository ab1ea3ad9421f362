"""The controller's settings (:class:`ControllerCfg`), its states (:class:`Mode`) and the record
of one state change (:class:`Transition`); the state machine itself is
:class:`meshmimic_envs.deploy.controller.G1Controller`."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from meshmimic_envs.deploy.metadata import COMMAND_HZ
from meshmimic_envs.deploy.safety import SafetyCfg


class Mode(StrEnum):
    """The controller's states."""

    IDLE = "idle"
    STAND_UP = "stand_up"
    RUN = "run"
    DAMPING = "damping"
    ESTOP = "estop"


@dataclass(kw_only=True)
class ControllerCfg:
    """The controller's timing and limits (units per field)."""

    stand_up_s: float = 2.0
    """Duration of the ramp to the reference's first frame, s (0: straight to run)."""
    stand_up_kp_scale: float = 8.0
    """Stand-up stiffness relative to the bundle's kp (unitless). The BeyondMimic gains are made
    for a policy that compensates gravity and balances: in sim2sim a PD hold of the stance with
    them tips over after 1.4 s (x 4: 1.8 s; x 8 holds), so the ramp, which has no policy yet,
    holds the robot stiffer."""
    stand_up_kd_scale: float = 2.0
    """Stand-up damping relative to the bundle's kd (unitless)."""
    auto_run: bool = True
    """Enter ``run`` when the stand-up ramp ends (else stay in ``stand_up`` until
    :meth:`G1Controller.run_policy`)."""
    fall_tilt_rad: float = 0.8
    """Pelvis tilt counted as a fall in the summary, rad."""
    fall_height: float = 0.4
    """Torso height (motion capture) below which a fall is counted, m."""
    command_hz: float = COMMAND_HZ
    """Rate of motor commands and safety checks, Hz (the G1: 500; a multiple of the policy rate).
    """
    align_yaw: bool = True
    """On entering ``run``, turn the IMU's heading onto the reference torso's heading at
    ``start_frame`` (the robot is placed where the clip starts; a real IMU's yaw is arbitrary)."""
    start_frame: int = 0
    """Reference frame (at the policy rate) that ``stand_up`` goes to and ``run`` starts from;
    frames before it are skipped (a clip's lead-in, or a start inside a gait cycle)."""
    loop: tuple[int, int] | None = None
    """``(end, period)``, frames: a reference made of repeated gait cycles goes on at ``end -
    period`` each time it reaches ``end``, its torso position shifted by one cycle's displacement,
    so it never ends (None: the last frame is held)."""
    max_late_s: float = 0.1
    """A loop that falls this far behind its schedule skips ahead instead of catching up, s."""
    watchdog_s: float | None = 0.1
    """Wall time without a new tick after which a watchdog thread sends damping, and keeps sending
    it every control period until the loop comes back (which then latches damping), s; None: no
    watchdog. Only on backends whose clock is the wall clock (``backend.clock == "wall"``, the
    robot), unless ``watchdog_sim_clock``: a lockstep simulator's robot does not move while the
    loop stalls."""
    watchdog_sim_clock: bool = False
    """Run the watchdog on a simulation-clock backend as well (tests of the watchdog)."""
    safety: SafetyCfg = field(default_factory=SafetyCfg)
    """The safety layer."""


@dataclass(frozen=True, kw_only=True)
class Transition:
    """One state change."""

    time: float
    """Controller clock, s."""
    source: Mode
    target: Mode
    reason: str

    def to_json(self) -> dict:
        return {
            "time": round(self.time, 4),
            "from": self.source.value,
            "to": self.target.value,
            "reason": self.reason,
        }
