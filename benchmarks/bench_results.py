"""Benchmark results rows (``meshmimic_envs.train.results``, schema ``meshmimic-bench-results``
v1) from ``meshmimic bench`` output folders: every trial evaluated in play mode with its
deterministic policy from frame 0 and from K seeded random start frames, its training figures and
the command that made it; plus the learning curves of all folders side by side and the
leaderboard. Issue 16.

    OMP_NUM_THREADS=1 python benchmarks/bench_results.py \\
        --bench runs/bench16/ppo,runs/bench16/sac,runs/bench16/ppo_nostateest \\
        --random-starts 10 --hardware "2 shared CPU cores, load 9-16" \\
        --out benchmarks/results/bench16.json --plot docs/img/bench16_curves.png

``--append`` adds the rows to an existing results file instead of replacing it. Without
``--bench``, nothing is trained or evaluated: ``--out``'s rows are read and ``--plot-results``
draws them (the figures of every row, whatever made it; the curves of ``--plot`` need the run
folders, which a results file does not hold):

    python benchmarks/bench_results.py --out benchmarks/results/bench16.json \\
        --plot-results docs/img/bench16_results.png
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

SKIP = {"scenes", "algo", "seed", "timesteps", "out", "progress_bar", "tensorboard", "env_id"}


def cli_of(bench: dict) -> str:
    """The ``meshmimic bench`` command line of a bench's recorded config (the fields of its base
    ``TrainCfg`` that differ from the defaults as ``--set``)."""
    from meshmimic_envs.train.config import TrainCfg, cfg_to_dict

    default = cfg_to_dict(TrainCfg())
    base = bench["base"]
    parts = [
        "meshmimic bench",
        f"--scenes {','.join(bench['scenes'])}",
        f"--algos {','.join(bench['algos'])}",
        f"--seeds {','.join(map(str, bench['seeds']))}",
        f"--timesteps {bench['timesteps']}",
        f"--workers {bench['workers']}",
    ]

    bench_defaults = {"vec_env": "dummy", "eval_episodes": 1, "video": False, "checkpoint_every": 0}

    def value(v) -> str:
        return v if isinstance(v, str) else json.dumps(v)

    def walk(prefix: str, ours: dict, theirs: dict):
        for k, v in ours.items():
            key = f"{prefix}{k}"
            if key in SKIP:
                continue
            if key in bench_defaults:  # the bench command's own defaults differ from TrainCfg's
                if v != bench_defaults[key]:
                    parts.append(f"--set {key}={value(v)}")
            elif key == "num_envs":
                parts.append(f"--num-envs {v}")
            elif key == "net_arch" and v != theirs.get(k):
                parts.append(f"--net-arch {','.join(map(str, v))}")
            elif key == "state_estimation" and v is False:
                parts.append("--no-state-est")
            elif isinstance(v, dict) and k != "env_kwargs":
                walk(f"{key}.", v, theirs.get(k, {}))
            elif k == "env_kwargs":
                for kk, vv in v.items():
                    parts.append(f"--set env_kwargs.{kk}={value(vv)}")
            elif v != theirs.get(k):
                parts.append(f"--set {key}={value(v)}")

    walk("", base, default)
    return " ".join(parts)


def settings_of(cfg) -> str:
    """A short description of a trial's algorithm settings."""
    arch = "-".join(map(str, cfg.net_arch))
    head = f"{cfg.num_envs} robots ({cfg.vec_env}), {arch} {cfg.activation}"
    if cfg.algo in ("ppo", "recurrentppo"):
        p = cfg.ppo
        return (
            f"{head}, n_steps {p.n_steps}, minibatch {p.batch_size}, {p.n_epochs} epochs, "
            f"lr {p.learning_rate:g}, target_kl {p.target_kl}, log_std_init {p.log_std_init}, "
            f"ent {p.ent_coef}"
        )
    o = cfg.off_policy
    ratio = o.gradient_steps / (o.train_freq * cfg.num_envs)
    return (
        f"{head}, {o.gradient_steps} gradient step per {o.train_freq} vector step "
        f"({ratio:.3g} per sample), batch {o.batch_size}, buffer {o.buffer_size}, "
        f"learning_starts {o.learning_starts}, lr {o.learning_rate:g}"
    )


def plot(rows: list[dict], out: str) -> None:
    """Training curves per scene: episode length (monitor) and per-episode tracking reward
    (progress.csv), mean over seeds with a min-max band, one line per (algorithm, env variant)."""
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from meshmimic_envs.atomic import atomic_path
    from meshmimic_envs.train.curves import read_monitor, read_progress, smoothed_curve

    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    fig, axes = plt.subplots(2, len(scenes), figsize=(5 * len(scenes), 7), squeeze=False)
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        variant = "NoStateEst" if "NoStateEst" in r["env_id"] else "v0"
        groups.setdefault((r["scene"], f"{r['algo']} -{variant}"), []).append(r)
    colors = {}
    for (scene, label), rs in groups.items():
        col = scenes.index(scene)
        color = colors.setdefault(label, f"C{len(colors)}")
        mons = [read_monitor(Path(r["run"]) / "monitor.csv") for r in rs]
        mons = [m for m in mons if len(m["length"])]
        if mons:
            grid = np.linspace(0, max(m["timesteps"][-1] for m in mons), 150)
            ys = np.stack([smoothed_curve(m, grid, "length", window=50) for m in mons])
            ax = axes[0, col]
            ax.plot(grid / 1e3, np.nanmean(ys, 0), color=color, label=f"{label} ({len(mons)})")
            ax.fill_between(grid / 1e3, np.nanmin(ys, 0), np.nanmax(ys, 0), color=color, alpha=0.2)
        curves = []
        for r in rs:
            prog = read_progress(Path(r["run"]) / "progress.csv")
            x = prog.get("time/total_timesteps")
            y = prog.get("tracking/episode_tracking_reward")
            if x is not None and y is not None and np.isfinite(y).any():
                ok = np.isfinite(y)
                curves.append((x[ok], y[ok]))
        if curves:
            grid = np.linspace(0, max(c[0][-1] for c in curves), 100)
            ys = np.stack([np.interp(grid, x, y, left=np.nan) for x, y in curves])
            ax = axes[1, col]
            ax.plot(grid / 1e3, np.nanmean(ys, 0), color=color, label=label)
            ax.fill_between(grid / 1e3, np.nanmin(ys, 0), np.nanmax(ys, 0), color=color, alpha=0.2)
    for col, scene in enumerate(scenes):
        axes[0, col].set_title(scene)
        axes[0, col].set_ylabel("training episode length (steps)")
        axes[1, col].set_ylabel("tracking reward per episode")
        for ax in axes[:, col]:
            ax.set_xlabel("samples (thousands)")
            ax.grid(alpha=0.3)
        axes[0, col].legend(fontsize=7)
    fig.suptitle("meshmimic bench (issue 16): mean over seeds, band min-max")
    fig.tight_layout()
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=80, format="png")
    plt.close(fig)


PANELS = (
    ("episode_length_frame0", "steps from frame 0"),
    ("episode_length_random_starts", "mean steps from the random starts"),
    ("tracking_reward", "tracking reward / step (0-5)"),
)


def plot_results(rows: list[dict], out: str) -> None:
    """The rows of a results file: per scene (columns) and figure (rows of panels), one bar per
    (algorithm, env variant) at the mean over its seeds, each seed a dot (the file alone: no run
    folders needed)."""
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from meshmimic_envs.atomic import atomic_path

    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    labels = list(
        dict.fromkeys(
            f"{r['algo']} -{'NoStateEst' if 'NoStateEst' in r['env_id'] else 'v0'}" for r in rows
        )
    )
    fig, axes = plt.subplots(
        len(PANELS), len(scenes), figsize=(3.6 * len(scenes), 2.6 * len(PANELS)), squeeze=False
    )
    for col, scene in enumerate(scenes):
        for row_i, (field, name) in enumerate(PANELS):
            ax = axes[row_i, col]
            for i, label in enumerate(labels):
                algo, variant = label.split(" -")
                ys = [
                    r[field]
                    for r in rows
                    if r["scene"] == scene
                    and r["algo"] == algo
                    and ("NoStateEst" in r["env_id"]) == (variant == "NoStateEst")
                    and r.get(field) is not None
                ]
                if not ys:
                    continue
                ax.bar(i, float(np.mean(ys)), color=f"C{i}", alpha=0.5, label=label)
                ax.plot(np.full(len(ys), i), ys, "o", color=f"C{i}", ms=4)
            ax.set_xticks(range(len(labels)), labels, rotation=20, fontsize=7)
            ax.set_ylabel(name, fontsize=8)
            ax.grid(axis="y", alpha=0.3)
        axes[0, col].set_title(scene)
    samples = sorted({r["samples"] for r in rows})
    fig.suptitle(
        f"meshmimic bench results ({len(rows)} rows, {'/'.join(map(str, samples))} samples "
        "a trial): bar = mean over seeds, dot = one seed; play mode, deterministic",
        fontsize=9,
    )
    fig.tight_layout()
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=80, format="png")
    plt.close(fig)


def main(argv=None) -> int:
    from meshmimic_envs.train.config import load_train_cfg
    from meshmimic_envs.train.evaluate import evaluate
    from meshmimic_envs.train.results import (
        append_rows,
        leaderboard,
        load_results,
        row_from_trial,
        write_results,
    )

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--bench",
        default="",
        help="comma-separated `meshmimic bench` --out folders (none: "
        "read --out's rows and only draw them)",
    )
    p.add_argument("--random-starts", type=int, default=10)
    p.add_argument("--hardware", default="")
    p.add_argument("--out", required=True, help="results JSON (schema meshmimic-bench-results)")
    p.add_argument("--append", action="store_true", help="add to --out instead of replacing it")
    p.add_argument("--plot", default=None, help="PNG of the training curves")
    p.add_argument("--plot-results", default=None, help="PNG of the rows' figures (the file alone)")
    args = p.parse_args(argv)
    if not args.bench:
        rows = load_results(args.out)
        print(leaderboard(rows))
        if args.plot:
            plot(rows, args.plot)
        if args.plot_results:
            plot_results(rows, args.plot_results)
            print(args.plot_results)
        return 0
    rows = []
    for folder in [Path(b) for b in args.bench.split(",") if b]:
        result = json.loads((folder / "results.json").read_text())
        command = cli_of(result["bench"])
        for trial in result["trials"]:
            if trial.get("error"):
                print(f"skipped {trial['run']}: {trial['error'][:200]}")
                continue
            run = Path(trial["run"])
            cfg = load_train_cfg(run)
            ev = evaluate(
                run, episodes=1, random_starts=args.random_starts, out=run / "eval_random"
            )
            row = row_from_trial(
                run,
                ev,
                settings=settings_of(dataclasses.replace(cfg)),
                hardware=args.hardware,
                command=command,
            )
            rows.append(row)
            print(json.dumps({k: row[k] for k in list(row)[:10]}), flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    (append_rows if args.append else write_results)(args.out, rows)
    rows = load_results(args.out)  # with --append, the earlier rows too
    print(leaderboard(rows))
    if args.plot:
        plot(rows, args.plot)
        print(args.plot)
    if args.plot_results:
        plot_results(rows, args.plot_results)
        print(args.plot_results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
