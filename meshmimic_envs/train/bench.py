"""``bench(cfg)``: an RL benchmark, algorithms x scenes x seeds under one budget, each trial its own
job.

Every trial is :func:`~meshmimic_envs.train.train.train` of one (scene, algorithm, seed) into
``<out>/<scene>/<algo>/seed<k>/`` with the shared ``base`` settings. Trials run in a local process
pool (``spawn``, ``workers`` at a time) or, with ``backend="ray"``, as Ray tasks on an existing
cluster (or a local Ray instance): the same function, no home-made scheduler. A failing trial is
recorded with its error and does not stop the others.

Outputs: ``results.json`` (one row per trial), ``results.md`` (mean +- std over seeds per scene and
algorithm) and ``curves_<scene>.png`` (episode return and length against control steps, mean over
seeds with a min-max band). "Final" figures are the means over the last 10 % of a trial's training
episodes.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
import traceback
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from meshmimic_envs.atomic import atomic_path, write_text_atomic
from meshmimic_envs.errors import MeshMimicError
from meshmimic_envs.train.config import BenchCfg, TrainCfg, cfg_to_dict, train_cfg_from_dict
from meshmimic_envs.train.curves import read_monitor, smoothed_curve
from meshmimic_envs.train.train import train, write_json

RAY_INSTALL = "pip install 'ray[default]'"


def trial_cfgs(cfg: BenchCfg) -> list[TrainCfg]:
    """The trials of ``cfg``, scene-major, then algorithm, then seed."""
    return [
        dataclasses.replace(
            cfg.base,
            scenes=(scene,),
            env_id=None,
            algo=algo,
            seed=seed,
            timesteps=cfg.timesteps,
            init=None,
            out=str(Path(cfg.out) / scene / algo / f"seed{seed}"),
        )
        for scene in cfg.scenes
        for algo in cfg.algos
        for seed in cfg.seeds
    ]


def final_stats(monitor: dict[str, np.ndarray], fraction: float = 0.1) -> dict[str, float]:
    """Mean return and length over the last ``fraction`` of the episodes (at least one)."""
    n = len(monitor["return"])
    if n == 0:
        return {"final_return": float("nan"), "final_episode_length": float("nan"), "episodes": 0}
    k = max(1, int(round(fraction * n)))
    return {
        "final_return": float(monitor["return"][-k:].mean()),
        "final_episode_length": float(monitor["length"][-k:].mean()),
        "episodes": n,
    }


def run_trial(cfg_dict: dict[str, Any]) -> dict[str, Any]:
    """Train one trial (a :class:`TrainCfg` as a dict, so that any backend can ship it); returns its
    row."""

    cfg = train_cfg_from_dict(cfg_dict, where="bench trial")
    row: dict[str, Any] = {
        "scene": cfg.scenes[0],
        "algo": cfg.algo,
        "seed": cfg.seed,
        "run": cfg.out,
    }
    t0 = time.perf_counter()
    try:
        run = train(cfg)
    except Exception as exc:  # a trial's failure is a result, not the end of the benchmark
        row.update(
            error=f"{type(exc).__name__}: {exc}",
            traceback=traceback.format_exc(),
            wall_s=time.perf_counter() - t0,
        )
        return row
    record = json.loads((run / "config.json").read_text())
    row.update(
        wall_s=record.get("wall_s"),
        steps_per_s=record.get("steps_per_s"),
        **final_stats(read_monitor(run / "monitor.csv")),
    )
    if (run / "eval.json").is_file():
        ev = json.loads((run / "eval.json").read_text())
        row.update(
            {f"eval_{k}": ev[k] for k in ("success_rate", "mpkpe_mm", "episode_length", "return")}
        )
    return row


def _init_worker(sys_path: list[str]) -> None:
    sys.path[:] = sys_path  # spawned workers see the parent's import path (custom env modules)
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def run_local(
    jobs: list[dict[str, Any]], workers: int, on_done: Callable[[dict], None]
) -> list[dict]:
    """Each job in its own process of a ``spawn`` pool of ``workers``; rows in job order."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from tqdm import tqdm

    rows: list[dict | None] = [None] * len(jobs)
    with ProcessPoolExecutor(
        max_workers=workers,
        mp_context=mp.get_context("spawn"),
        initializer=_init_worker,
        initargs=(list(sys.path),),
    ) as pool:
        futures = {pool.submit(run_trial, job): i for i, job in enumerate(jobs)}
        for fut in tqdm(as_completed(futures), total=len(jobs), desc="bench trials"):
            rows[futures[fut]] = fut.result()
            on_done(rows[futures[fut]])
    return rows  # type: ignore[return-value]


def run_ray(
    jobs: list[dict[str, Any]], cfg: BenchCfg, on_done: Callable[[dict], None]
) -> list[dict]:
    """Each job as a Ray task with ``cfg.cpus_per_trial`` CPUs; rows in job order."""
    try:
        import ray
    except ImportError as exc:
        raise MeshMimicError(f"--backend ray needs Ray: {RAY_INSTALL}") from exc
    started = not ray.is_initialized()
    local = cfg.ray_address is None and not os.environ.get("RAY_ADDRESS")
    ray.init(
        address=cfg.ray_address,
        ignore_reinit_error=True,
        **({"include_dashboard": False, "num_cpus": os.cpu_count()} if local else {}),
        runtime_env={
            "env_vars": {
                "OMP_NUM_THREADS": "1",
                "PYTHONPATH": os.pathsep.join(p for p in sys.path if p),
            }
        },
    )
    task = ray.remote(num_cpus=cfg.cpus_per_trial)(run_trial)
    refs = [task.remote(job) for job in jobs]
    index = {ref: i for i, ref in enumerate(refs)}
    rows: list[dict | None] = [None] * len(jobs)
    pending = list(refs)
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        rows[index[done[0]]] = ray.get(done[0])
        on_done(rows[index[done[0]]])
    if started:
        ray.shutdown()
    return rows  # type: ignore[return-value]


def bench(cfg: BenchCfg) -> dict[str, Any]:
    """Run every trial of ``cfg`` on its backend; write ``results.json``, ``results.md`` and the
    curves."""

    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [cfg_to_dict(t) for t in trial_cfgs(cfg)]
    finished: list[dict] = []

    def on_done(row: dict) -> None:
        finished.append(row)
        write_json(out / "results.partial.json", finished)

    t0 = time.perf_counter()
    rows = (
        run_ray(jobs, cfg, on_done)
        if cfg.backend == "ray"
        else run_local(jobs, cfg.workers, on_done)
    )
    result = {"bench": cfg_to_dict(cfg), "wall_s": time.perf_counter() - t0, "trials": rows}
    write_json(out / "results.json", result)
    (out / "results.partial.json").unlink(missing_ok=True)
    md = out / "results.md"
    write_text_atomic(md, results_table(rows))
    result["plots"] = [str(p) for p in plot_curves(rows, out)]
    return result


def _mean_std(values: list[float]) -> str:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if v.size == 0:
        return "-"
    return f"{v.mean():.3g} ± {v.std():.2g}" if v.size > 1 else f"{v[0]:.3g}"


def results_table(rows: list[dict[str, Any]]) -> str:
    """Markdown: per (scene, algorithm), mean ± std over seeds of the final and eval figures."""
    cols = [
        ("final_return", "final return"),
        ("final_episode_length", "final ep. length (steps)"),
        ("eval_success_rate", "eval success"),
        ("eval_mpkpe_mm", "eval MPKPE (mm)"),
        ("steps_per_s", "steps/s"),
        ("wall_s", "wall (s)"),
    ]
    lines = [
        "| scene | algo | seeds | " + " | ".join(c[1] for c in cols) + " |",
        "|" + "---|" * (len(cols) + 3),
    ]
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["scene"], r["algo"]), []).append(r)
    for (scene, algo), rs in groups.items():
        ok = [r for r in rs if "error" not in r]
        cells = [_mean_std([r.get(k) for r in ok]) for k, _ in cols]
        failed = len(rs) - len(ok)
        seeds = f"{len(ok)}" + (f" ({failed} failed)" if failed else "")
        lines.append(f"| {scene} | {algo} | {seeds} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_curves(rows: list[dict[str, Any]], out: Path, points: int = 200) -> list[Path]:
    """``curves_<scene>.png``: return and episode length against control steps, one line per
    algorithm."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for scene in dict.fromkeys(r["scene"] for r in rows):
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
        for algo in dict.fromkeys(r["algo"] for r in rows if r["scene"] == scene):
            mons = [
                read_monitor(Path(r["run"]) / "monitor.csv")
                for r in rows
                if r["scene"] == scene and r["algo"] == algo and "error" not in r
            ]
            mons = [m for m in mons if len(m["return"])]
            if not mons:
                continue
            grid = np.linspace(0, max(m["timesteps"][-1] for m in mons), points)
            for ax, key in zip(axes, ("return", "length"), strict=True):
                curves = np.stack([smoothed_curve(m, grid, key) for m in mons])
                with warnings.catch_warnings():  # grid points before a seed's first episode
                    warnings.simplefilter("ignore", RuntimeWarning)
                    mean, lo, hi = (f(curves, 0) for f in (np.nanmean, np.nanmin, np.nanmax))
                (line,) = ax.plot(grid, mean, label=f"{algo} ({len(mons)} seeds)")
                if len(mons) > 1:
                    ax.fill_between(grid, lo, hi, alpha=0.2, color=line.get_color())
        for ax, label in zip(
            axes, ("episode return", "episode length (control steps)"), strict=True
        ):
            ax.set_xlabel("control steps")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        axes[0].legend()
        fig.suptitle(f"{scene}: training curves (trailing 20-episode mean)")
        fig.tight_layout()
        path = out / f"curves_{scene}.png"
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=100)
        plt.close(fig)
        paths.append(path)
    return paths
