"""How long a policy bundle stays up in the sim2sim, from several start frames of its clip.

The controller (50 Hz policy, safety layer) drives the in-process sim2sim simulator in lockstep
(its default physics: 500 Hz torque PD, 4 ms motor delay, foot friction 0.8), starting in the
reference state of each start frame (``--sim-start reference`` of ``meshmimic deploy``), without a
stand-up. This is the DDS run's physics and controller without the DDS transport, so a sweep over
start frames and checkpoints takes seconds per run; confirm a result over DDS with ``meshmimic
deploy --backend sim2sim --sync lockstep``.

    python benchmarks/sim2sim_survival.py BUNDLE --scene Walk1 --frames 0,50,100 --duration 10

Prints one line per start frame and a Markdown table (time up, the reference frame reached, the
first safety event); ``--plot FILE.png`` also draws the time up per start frame.
"""

from __future__ import annotations

import argparse
import json
import logging

import numpy as np
from tqdm import tqdm

from meshmimic_envs.deploy.backends.mujoco_sim import LockstepBackend, MujocoSim, SimCfg
from meshmimic_envs.deploy.bundle import load_bundle
from meshmimic_envs.deploy.controller import ControllerCfg, G1Controller
from meshmimic_envs.deploy.observation import clip_at_rate, reference_state
from meshmimic_envs.scenes import load_scene


def survival(bundle, scene, frame: int, duration_s: float, sim_cfg: SimCfg, loop=None) -> dict:
    """One run from the reference state at ``frame`` (``loop``: ``ControllerCfg.loop``): the
    controller's summary, plus the simulator's fall time."""
    clip = clip_at_rate(
        bundle.clip if bundle.clip is not None else scene.clip, bundle.metadata.control_hz
    )
    sim = MujocoSim(sim_cfg, scene.terrain)
    sim.reset(*reference_state(clip, bundle.metadata.control_hz, frame))
    cfg = ControllerCfg(
        stand_up_s=0.0, command_hz=bundle.metadata.control_hz, start_frame=frame, loop=loop
    )
    ctl = G1Controller(bundle, LockstepBackend(sim), clip=clip, cfg=cfg)
    summary = ctl.run(duration_s)
    summary["fell_at_s"] = sim.fell_at
    return summary


def plot(rows: list[dict], duration_s: float, path: str, title: str) -> None:
    """Bar chart of the time up (s) per start frame, the run's length dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from meshmimic_envs.atomic import atomic_path

    fig, ax = plt.subplots(figsize=(max(4.0, 0.5 * len(rows) + 2), 3.0))
    x = np.arange(len(rows))
    up = [r["time_up_s"] for r in rows]
    ax.bar(x, up, color=["tab:green" if u >= duration_s - 1e-6 else "tab:red" for u in up])
    ax.axhline(duration_s, color="k", ls="--", lw=0.8)
    ax.set_xticks(x, [str(r["start_frame"]) for r in rows])
    ax.set_xlabel("start frame (50 Hz)")
    ax.set_ylabel("time up in the sim2sim (s)")
    ax.set_title(title, fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("bundle", help="policy bundle folder")
    p.add_argument("--scene", default=None, help="terrain and clip (default: the bundle's clip_id)")
    p.add_argument("--frames", default="0,50,100", help="start frames, comma-separated")
    p.add_argument("--duration", type=float, default=10.0, help="seconds per run (default 10)")
    p.add_argument("--friction", type=float, default=SimCfg.foot_friction, help="foot friction")
    p.add_argument("--delay", type=float, default=SimCfg.motor_delay_s, help="motor delay, s")
    p.add_argument(
        "--loop",
        type=int,
        nargs=2,
        metavar=("END", "PERIOD"),
        default=None,
        help="loop the reference (ControllerCfg.loop): at frame END go back PERIOD frames",
    )
    p.add_argument("--plot", default=None, help="also write a bar chart of the time up (PNG)")
    args = p.parse_args(argv)
    logging.disable(logging.WARNING)  # the controller logs each transition
    bundle = load_bundle(args.bundle)
    scene = load_scene(args.scene or bundle.metadata.clip_id)
    sim_cfg = SimCfg(foot_friction=args.friction, motor_delay_s=args.delay)
    rows = []
    for frame in tqdm([int(f) for f in args.frames.split(",")], desc="start frames"):
        s = survival(bundle, scene, frame, args.duration, sim_cfg, loop=args.loop)
        event = s["safety_events"][0] if s["safety_events"] else None
        row = {
            "start_frame": frame,
            "time_up_s": s["time_up_s"],
            "reference_frame": s["reference_frame"],
            "loops": s["reference_loops"],
            "final_state": s["final_state"],
            "first_event": f"{event['kind']}: {event['detail']}" if event else "",
        }
        rows.append(row)
        tqdm.write(json.dumps(row))
    loop = f", loop {tuple(args.loop)}" if args.loop else ""
    print(f"\n{args.bundle} on {scene.name}, friction {args.friction}, delay {args.delay} s{loop}")
    print("| start frame | time up (s) | frame reached | loops | state | first safety event |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['start_frame']} | {r['time_up_s']:.2f} | {r['reference_frame']} | {r['loops']} "
            f"| {r['final_state']} | {r['first_event']} |"
        )
    up = np.array([r["time_up_s"] for r in rows])
    if args.plot:
        plot(rows, args.duration, args.plot, title=f"{args.bundle} on {scene.name}{loop}")
    print(
        f"median {np.median(up):.2f} s; {int(np.sum(up >= args.duration - 1e-6))} of {len(up)} "
        f"runs up for {args.duration:g} s"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
