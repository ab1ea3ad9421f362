"""Learning curves of training runs: SB3's ``monitor.csv`` (one row per episode) and
``progress.csv`` (one row per log dump), and the figure of one run against its zero-action baseline.
"""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path

import numpy as np


def read_monitor(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """SB3 ``monitor.csv``: per episode ``return``, ``length`` and ``timesteps`` (cumulative steps
    at its end)."""
    path = Path(path)
    if not path.is_file():
        return {k: np.zeros(0) for k in ("return", "length", "timesteps")}
    data = np.genfromtxt(path, delimiter=",", skip_header=2, usecols=(0, 1), ndmin=2)
    if data.size == 0:
        return {k: np.zeros(0) for k in ("return", "length", "timesteps")}
    return {"return": data[:, 0], "length": data[:, 1], "timesteps": np.cumsum(data[:, 1])}


def smoothed_curve(
    monitor: dict[str, np.ndarray], grid: np.ndarray, key: str, window: int = 20
) -> np.ndarray:
    """A trailing ``window``-episode mean of ``key`` interpolated onto ``grid`` (control steps)."""
    y = monitor[key]
    if len(y) == 0:
        return np.full(len(grid), np.nan)
    c = np.cumsum(np.insert(y, 0, 0.0))
    idx = np.arange(1, len(y) + 1)
    lo = np.maximum(idx - window, 0)
    mean = (c[idx] - c[lo]) / (idx - lo)
    curve = np.interp(grid, monitor["timesteps"], mean)
    curve[grid < monitor["timesteps"][0]] = np.nan
    return curve


def _float(text: str | None) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return float("nan")


def read_progress(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """SB3 ``progress.csv`` as columns (floats; NaN where a dump lacks a key)."""
    path = Path(path)
    if not path.is_file():
        return {}
    text = path.read_text().replace("\x00", "")  # SB3's header rewrite can leave NUL padding
    rows = [r for r in csv.DictReader(io.StringIO(text)) if any(r.values())]
    keys = list(rows[0]) if rows else []
    return {k: np.array([_float(r.get(k)) for r in rows]) for k in keys}


def read_tensorboard(tb_dir: str | os.PathLike) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Scalars of a run's TensorBoard event files: ``tag -> (steps, values)``.

    Preferred to ``progress.csv``, whose SB3 writer rewrites the file when a dump brings new keys
    and can leave rows misaligned with the header."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for events in sorted(Path(tb_dir).glob("**/events.out.tfevents.*")):
        acc = EventAccumulator(str(events), size_guidance={"scalars": 0})
        acc.Reload()
        for tag in acc.Tags()["scalars"]:
            ev = acc.Scalars(tag)
            out[tag] = (
                np.array([e.step for e in ev], float),
                np.array([e.value for e in ev], float),
            )
    return out


def tracking_reward_curve(progress: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """``(timesteps, r)``, ``r`` the mean per-step sum of the ``*_error_exp`` tracking reward
    terms (``tracking/reward_*_error_exp`` of the log dumps)."""
    keys = [k for k in progress if k.startswith("tracking/reward_") and k.endswith("_error_exp")]
    if not keys or "time/total_timesteps" not in progress:
        return np.zeros(0), np.zeros(0)
    return progress["time/total_timesteps"], np.sum([progress[k] for k in keys], axis=0)


def plot_run(
    run_dir: str | os.PathLike,
    out: str | os.PathLike,
    *,
    baseline: dict | None = None,
    title: str = "",
) -> Path:
    """A PNG of episode length, episode return and per-step tracking reward against control steps,
    with the zero-action baseline (``episode_length``, ``return``, ``tracking_reward``) dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter

    run = Path(run_dir)
    mon = read_monitor(run / "monitor.csv")
    steps, track = tracking_reward_curve(read_progress(run / "progress.csv"))  # without TensorBoard
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    if len(mon["return"]):
        grid = np.linspace(mon["timesteps"][0], mon["timesteps"][-1], 300)
        axes[0].plot(
            grid, smoothed_curve(mon, grid, "length", window=50), label="PPO (50-episode mean)"
        )
        axes[1].plot(
            grid, smoothed_curve(mon, grid, "return", window=50), label="PPO (50-episode mean)"
        )
    tb = read_tensorboard(run / "tb") if (run / "tb").is_dir() else {}
    per_episode = "tracking/episode_tracking_reward" in tb
    if per_episode:
        steps, track = tb["tracking/episode_tracking_reward"]
    elif any(k.endswith("_error_exp") for k in tb):
        keys = [k for k in tb if k.startswith("tracking/reward_") and k.endswith("_error_exp")]
        steps, track = tb[keys[0]][0], np.sum([tb[k][1] for k in keys], axis=0)
    axes[2].plot(steps, track, label="PPO (per rollout)")
    labels = (
        "episode length (control steps)",
        "episode return",
        "tracking reward per episode" if per_episode else "tracking reward per step",
    )
    track_key = "episode_tracking_reward" if per_episode else "tracking_reward"
    for ax, label, key in zip(axes, labels, ("episode_length", "return", track_key), strict=True):
        if baseline is not None and key in baseline:
            ax.axhline(baseline[key], color="k", ls="--", lw=1, label="zero action")
        ax.set_xlabel("control steps (50 per simulated second)")
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x / 1e3:g}k"))
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(title or run.name)
    fig.tight_layout()
    out = Path(out)
    tmp = out.with_name(out.stem + ".tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    os.replace(tmp, out)
    return out
