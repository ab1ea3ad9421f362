"""A chain of training stages' learning curve from frame 0: every checkpoint evaluated in play mode
with the deterministic policy from frame 0 (one episode: exact, since the env and the policy are
deterministic), plotted against the chain's samples beside the training distribution's own curves
(episode length and per-episode tracking reward from each stage's ``progress.csv``). Issue 16.

    OMP_NUM_THREADS=1 python benchmarks/train_frame0_curve.py \\
        --stages /work/runs/train/cb1s,/work/runs/train/cb1t \\
        --json /work/runs/train/cb1_curve.json --out docs/img/train16_cb1_frame0.png \\
        [--offset 0] [--replot]

A stage started with ``--init`` from the previous stage's final model counts its samples from 0:
pass the stages in order; each adds its own samples to the previous stage's ``num_timesteps``.
A stage that branches from another's end (two fine-tunes of one checkpoint) is a second
``--stages`` chain, drawn as its own line. Points already in ``--json`` (same stage and samples)
are not evaluated again, so the script can be rerun while a stage trains to evaluate only its new
checkpoints. Checkpoints are
``checkpoints/model_<N>_steps.zip`` with their VecNormalize statistics plus the stage's final
``model.zip`` (``benchmarks/train_curves.py`` has the same layout and adds random starts).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from train_curves import as_run, checkpoints, training_curves


def stage_samples(stage: Path) -> int:
    """Samples a stage ran: its recorded ``num_timesteps``, else its newest checkpoint's."""
    record = json.loads((stage / "config.json").read_text())
    if record.get("num_timesteps"):
        return int(record["num_timesteps"])
    cks = checkpoints(stage)
    return cks[-1][0] if cks else 0


def main(argv=None) -> int:
    import numpy as np

    from meshmimic_envs.atomic import atomic_path, write_json_atomic
    from meshmimic_envs.train.evaluate import evaluate

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--stages",
        required=True,
        action="append",
        help="comma-separated run dirs, in training order; repeat for a branch (one line each)",
    )
    p.add_argument("--json", required=True, help="the evaluated points (read, extended, written)")
    p.add_argument("--out", default=None, help="PNG (none: evaluate only)")
    p.add_argument("--offset", type=int, default=0, help="samples before the first stage")
    p.add_argument("--replot", action="store_true", help="plot --json without evaluating")
    p.add_argument("--hline", type=float, default=None, help="a dashed line on the frame-0 plot")
    p.add_argument("--hline-label", default="", help="its legend label")
    p.add_argument("--title", default="")
    args = p.parse_args(argv)
    path = Path(args.json)
    saved = json.loads(path.read_text()) if path.is_file() else {"points": []}
    points = {(q["stage"], q["stage_samples"]): q for q in saved["points"]}
    chains: list[list[str]] = []
    train_curves, boundaries = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for chain in args.stages:
            offset = args.offset
            chains.append([])
            for stage in [Path(s) for s in chain.split(",") if s]:
                chains[-1].append(str(stage))
                train_curves[str(stage)] = training_curves(stage, offset)
                for samples, model, stats in [] if args.replot else checkpoints(stage):
                    if (str(stage), samples) in points:
                        continue
                    run = as_run(stage, model, stats, Path(tmp))
                    r = evaluate(run, episodes=1, out=Path(tmp))
                    q = {
                        "stage": str(stage),
                        "stage_samples": samples,
                        "samples": samples + offset,
                        "frame0_length": r["frame0"]["episode_length"],
                        "frame0_success": r["frame0"]["success_rate"],
                        "tracking_reward": r["tracking_reward"],
                        "episode_tracking_reward": r["episode_tracking_reward"],
                        "mpkpe_mm": r["frame0"]["mpkpe_mm"],
                        "clip_sha256": r["clip_sha256"],
                    }
                    points[(q["stage"], samples)] = q
                    print(json.dumps(q), flush=True)
                    write_json_atomic(path, {"points": sorted(points.values(), key=_key)})
                boundaries.setdefault(offset, []).append(stage.name)
                offset += stage_samples(stage)
    pts = sorted(points.values(), key=_key)
    if not args.replot:
        write_json_atomic(path, {"points": pts})
    if args.out is None:
        return 0

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 3.8))
    for chain in chains[::-1]:  # the first chain drawn last, on top
        mine = [q for q in pts if q["stage"] in chain]
        x = np.array([q["samples"] for q in mine]) / 1e6
        label = " -> ".join(Path(s).name for s in chain)
        axes[0].plot(x, [q["frame0_length"] for q in mine], "o-", ms=3, label=label)
        axes[1].plot(x, [q["episode_tracking_reward"] for q in mine], "o-", ms=3, label=label)
    for c in train_curves.values():
        if c["samples"]:
            sx = np.array(c["samples"]) / 1e6
            axes[2].plot(sx, c["ep_len"], color="k", lw=1)
            axes[1].plot(sx, c["ep_track"], color="0.5", lw=1)
    axes[1].plot([], [], color="0.5", lw=1, label="training episodes (SB3 mean)")
    if args.hline is not None:
        axes[0].axhline(args.hline, ls="--", color="r", lw=0.8, label=args.hline_label or None)
    axes[0].legend(fontsize=7)
    axes[1].legend(fontsize=7)
    labels = (
        "frame-0 episode: steps until it ends",
        "tracking reward per episode",
        "training distribution: episode length",
    )
    for ax, label in zip(axes, labels, strict=True):
        for b, names in boundaries.items():
            ax.axvline(b / 1e6, color="0.8", lw=0.8, zorder=0)
            if ax is axes[2]:
                name = "/".join(dict.fromkeys(names))
                ax.annotate(name, (b / 1e6, 0.02), xycoords=("data", "axes fraction"), fontsize=7)
        ax.set_xlabel("samples (millions)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    fig.suptitle(args.title or "play mode, deterministic policy; grey lines: stage starts")
    fig.tight_layout()
    with atomic_path(args.out) as tmp_png:
        fig.savefig(tmp_png, dpi=90, format="png")
    print(args.out)
    return 0


def _key(q: dict) -> tuple:
    return (q["samples"], q["stage"])


if __name__ == "__main__":
    raise SystemExit(main())
