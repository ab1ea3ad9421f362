"""Loop a cyclic motion (a walk, a run) into a longer one: find its best gait cycle and repeat it.

A short real capture of a steady gait holds a little more than one cycle. :func:`loop_motion`
finds the cycle ``[i, i + L)`` whose end state matches its start state best (joint positions
relative to the pelvis and joint velocities, both per frame), then repeats it, each repetition
shifted by the cycle's horizontal displacement, until the requested duration is reached.

The residual mismatch ``e = P[i] + d - P[i + L]`` (per joint, ``d`` the horizontal pelvis
displacement of one cycle) is spread linearly over the cycle: frame ``i + t`` of every repetition
gets ``(t / L) * e`` added, so the seam between repetitions is continuous in position and the
velocity changes only by ``e / L`` per frame. The heading is kept: the cycle's own yaw drift is
not compounded, so a straight walk stays straight.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from meshmimic_envs.errors import InvalidMotion
from meshmimic_envs.human.motion import HumanMotion


@dataclass(frozen=True, kw_only=True)
class GaitCycle:
    """The cycle :func:`find_cycle` picked."""

    start: int
    """First frame of the cycle (index into the source motion)."""
    length: int
    """Frames in one cycle (the frame ``start + length`` is the next cycle's first)."""
    displacement: np.ndarray
    """(3,) horizontal pelvis displacement over one cycle, m (z is 0)."""
    mismatch: float
    """RMS joint position mismatch at the seam, after removing the displacement, m."""


def _pelvis(motion: HumanMotion) -> np.ndarray:
    if "pelvis" in motion.parts:
        return motion.part("pelvis")
    return motion.positions.mean(axis=1)


def find_cycle(
    motion: HumanMotion, *, min_period_s: float = 0.8, max_period_s: float = 1.6
) -> GaitCycle:
    """The cycle ``[i, i + L)`` with ``L * dt`` in ``[min_period_s, max_period_s]`` whose end state
    matches its start best.

    Cost of a candidate: RMS difference of the pelvis-relative joint positions (m) plus
    ``dt`` times the RMS difference of the joint velocities (m/s * s), between frames ``i`` and
    ``i + L``.
    """
    pos = motion.positions
    n = motion.num_frames
    lo = max(2, int(np.ceil(min_period_s * motion.fps)))
    hi = int(np.floor(max_period_s * motion.fps))
    if n < lo + 2:
        raise InvalidMotion(
            f"{motion.source or 'HumanMotion'}: {n} frames ({motion.duration:.2f} s) hold no cycle "
            f"of at least {min_period_s} s to loop"
        )
    pelvis = _pelvis(motion)
    rel = pos - pelvis[:, None, :] * np.array([1.0, 1.0, 0.0])
    vel = np.gradient(pos, axis=0)  # m per frame
    best = None
    for length in range(lo, min(hi, n - 2) + 1):
        a = np.arange(1, n - length - 1)  # skip the end frames, whose gradient is one-sided
        if a.size == 0:
            continue
        pos_err = np.sqrt(np.mean(np.sum((rel[a + length] - rel[a]) ** 2, axis=-1), axis=-1))
        vel_err = np.sqrt(np.mean(np.sum((vel[a + length] - vel[a]) ** 2, axis=-1), axis=-1))
        cost = pos_err + vel_err
        k = int(np.argmin(cost))
        if best is None or cost[k] < best[0]:
            best = (float(cost[k]), int(a[k]), length)
    if best is None:
        raise InvalidMotion(f"{motion.source or 'HumanMotion'}: no loopable cycle found")
    _, start, length = best
    disp = pelvis[start + length] - pelvis[start]
    disp[2] = 0.0
    mismatch = pos[start] + disp - pos[start + length]
    return GaitCycle(
        start=start,
        length=length,
        displacement=disp,
        mismatch=float(np.sqrt(np.mean(np.sum(mismatch**2, axis=-1)))),
    )


def loop_motion(
    motion: HumanMotion,
    duration_s: float,
    *,
    min_period_s: float = 0.8,
    max_period_s: float = 1.6,
) -> tuple[HumanMotion, GaitCycle]:
    """``motion`` up to its best cycle's start, then that cycle repeated to ``duration_s`` seconds.

    Returns the looped motion (same joints, fps and parts; its ``source`` says it was looped) and
    the cycle used. Duration in seconds; periods in seconds.
    """
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise InvalidMotion(f"loop duration must be > 0 s, got {duration_s}")
    cycle = find_cycle(motion, min_period_s=min_period_s, max_period_s=max_period_s)
    i, length = cycle.start, cycle.length
    pos = motion.positions
    seam = pos[i] + cycle.displacement - pos[i + length]  # (J, 3)
    ramp = (np.arange(length) / length)[:, None, None]
    one_cycle = pos[i : i + length] + ramp * seam  # (L, J, 3)
    total = max(int(round(duration_s * motion.fps)) + 1, i + 1)
    repeats = int(np.ceil((total - i) / length))
    shifts = np.arange(repeats)[:, None, None, None] * cycle.displacement
    cycles = (one_cycle[None] + shifts).reshape(-1, pos.shape[1], 3)
    looped = np.concatenate([pos[:i], cycles], axis=0)[:total]
    source = (
        f"{motion.source}; looped: cycle of {length} frames from frame {i} "
        f"({length / motion.fps:.3f} s, seam mismatch {cycle.mismatch * 1000:.1f} mm) repeated "
        f"to {duration_s:g} s"
    )
    out = HumanMotion(
        joint_names=motion.joint_names,
        positions=looped,
        fps=motion.fps,
        parts=dict(motion.parts),
        source=source,
    )
    return out, cycle
