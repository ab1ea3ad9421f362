"""Reference-state initialisation: where in the clip an episode starts, and the start-state noise.

Adaptive sampling (BeyondMimic, Liao et al. 2025, Sec. IV-C): the clip is cut into bins of
``bin_duration_s``; each bin keeps an exponential moving average ``f_i`` of how often episodes
failed in it. Start bins are drawn with ``p_i ∝ sum_{k<K} lambda^k (f_{i+k} + u / N)``, so the bins
just before a hard part are drawn more often; ``u`` keeps a uniform floor; the last bin's weight is
replicated past the clip's end. The start frame is uniform inside the drawn bin."""

from __future__ import annotations

import numpy as np

from meshmimic_envs.envs.config import SamplingCfg
from meshmimic_envs.envs.frames import quat_from_euler_xyz


class StartFrameSampler:
    """Failure-weighted start-frame sampling over ``num_frames`` frames at ``fps``."""

    def __init__(self, num_frames: int, fps: float, cfg: SamplingCfg):
        self.cfg = cfg
        self.num_frames = num_frames
        last = max(num_frames - 1, 1)  # an episode must have at least one step left
        self.frames_per_bin = max(1, int(round(cfg.bin_duration_s * fps)))
        self.num_bins = max(1, int(np.ceil(last / self.frames_per_bin)))
        self._last = last
        self.failure_rate = np.zeros(self.num_bins)  # (N,) EMA of failures per bin
        self._cdf_of: bytes | None = None  # the failure rates the cached cdf was made from
        self._cdf = np.zeros(0)

    def bin_of(self, frame: int) -> int:
        return min(int(frame) // self.frames_per_bin, self.num_bins - 1)

    @property
    def probabilities(self) -> np.ndarray:
        """``p_i`` (N,), summing to 1."""
        cfg, n = self.cfg, self.num_bins
        if not cfg.adaptive:
            return np.full(n, 1.0 / n)
        w = self.failure_rate + cfg.uniform_ratio / n
        kernel = cfg.kernel_decay ** np.arange(max(cfg.kernel_size, 1))
        padded = np.concatenate([w, np.full(len(kernel) - 1, w[-1])])  # replicate the last bin
        p = np.array([padded[i : i + len(kernel)] @ kernel for i in range(n)])
        return p / p.sum()

    def sample(self, rng: np.random.Generator) -> int:
        """A start frame in ``[0, T-2]`` (a frame with a step after it)."""
        # rng.choice(num_bins, p=p) as NumPy's Generator computes it (the cdf of p normalised by
        # its last entry, one uniform draw, searchsorted to the right): the same draw and bin,
        # without choice's checks, and the cdf kept until the failure rates change
        key = self.failure_rate.tobytes()
        if key != self._cdf_of:
            cdf = self.probabilities.cumsum()
            cdf /= cdf[-1]
            self._cdf, self._cdf_of = cdf, key
        b = int(self._cdf.searchsorted(rng.random(), side="right"))
        lo = b * self.frames_per_bin
        hi = min(lo + self.frames_per_bin, self._last)
        return int(rng.integers(lo, max(hi, lo + 1)))

    def record(self, frame: int, failed: bool) -> None:
        """Update the failure EMA of ``frame``'s bin with one episode's outcome (``failed`` at
        ``frame``)."""
        b, a = self.bin_of(frame), self.cfg.failure_ema
        self.failure_rate[b] = (1 - a) * self.failure_rate[b] + a * float(failed)


def perturb_start_state(
    qpos: np.ndarray,
    qvel: np.ndarray,
    cfg: SamplingCfg,
    rng: np.random.Generator,
    joint_limits: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Add the start noise to a reference state ``qpos (36,)``, ``qvel (35,)`` (root quat wxyz).

    Pelvis position += U(+-root_pos_noise); orientation = q(roll, pitch, yaw noise) * q (world
    frame); velocities += U(+-...); joints += U(+-joint_pos_noise), clipped to ``joint_limits (29,
    2)``."""
    qpos, qvel = qpos.copy(), qvel.copy()
    qpos[:3] += rng.uniform(-1, 1, 3) * cfg.root_pos_noise
    rpy = rng.uniform(-1, 1, 3) * cfg.root_rot_noise
    qpos[3:7] = _quat_mul4(quat_from_euler_xyz(*rpy).tolist(), qpos[3:7].tolist())
    qpos[3:7] /= np.linalg.norm(qpos[3:7])
    qvel[:3] += rng.uniform(-1, 1, 3) * cfg.root_lin_vel_noise
    qvel[3:6] += rng.uniform(-1, 1, 3) * cfg.root_ang_vel_noise
    qpos[7:] = np.clip(
        qpos[7:] + rng.uniform(-1, 1, len(qpos) - 7) * cfg.joint_pos_noise,
        joint_limits[:, 0],
        joint_limits[:, 1],
    )
    return qpos, qvel


def _quat_mul4(a: list[float], b: list[float]) -> list[float]:
    """``frames.quat_mul`` of two single quaternions (wxyz) on Python floats: the same products
    and sums in the same order (NumPy's elementwise float64 operations and Python's give the
    same floats), without the array stacking."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return [
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ]
