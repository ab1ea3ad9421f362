"""Export a trained run per scene as a committed policy bundle with its figures (issue 16).

For each ``SCENE=RUN`` pair: ``export_policy(RUN)`` into ``assets/policies/<scene>-nostateest/``
(``<scene>-stateest/`` for a run on the state-estimation env ``MeshMimic-<Scene>-v0``)
(ONNX + metadata, the residual offset and the observation normalisation baked in), a
``deploy.json`` (start in the reference state of frame 0, no stand-up), the bundle evaluated as
``meshmimic eval --bundle DIR --random-starts K`` (play mode, deterministic, frame 0 and K seeded
random starts), the in-process lockstep sim2sim from frame 0 over the whole clip
(``benchmarks/sim2sim_survival.py``'s run: torque PD at 500 Hz, 4 ms motor delay, foot friction
0.8) and a README with the training commands given in ``--commands FILE`` (a JSON object
``{scene: [command, ...]}``) and these figures::

    OMP_NUM_THREADS=1 python benchmarks/export_scene_bundles.py CB2=runs/ft1_CB2 JB1=runs/ft1_JB1 \\
        --commands runs/commands.json --random-starts 10 --json runs/evals/bundles.json

``--dry-run`` evaluates the runs' exports in a temporary folder and writes nothing under assets/.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def sim2sim_seconds(bundle_dir: Path, scene: str) -> dict:
    """Seconds up in the in-process lockstep sim2sim from frame 0 over the whole clip."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from sim2sim_survival import survival

    from meshmimic_envs.deploy.backends.mujoco_sim import SimCfg
    from meshmimic_envs.deploy.bundle import load_bundle
    from meshmimic_envs.scenes import load_scene

    logging.disable(logging.WARNING)
    bundle = load_bundle(bundle_dir)
    sc = load_scene(scene)
    duration = (len(sc.clip.joint_pos) - 1) / float(sc.clip.fps)
    s = survival(bundle, sc, 0, duration, SimCfg())
    fell = s.get("fell_at_s")
    return {
        "duration_s": duration,
        "time_up_s": float(fell) if fell is not None else duration,
        "fell": fell is not None,
        "state": s.get("state"),
    }


def presets_of(run: str) -> str:
    """The ``gym.make`` presets of the run's last stage, as ``gentle=True, action_offset=...``."""
    from meshmimic_envs.train.config import load_train_cfg

    kw = load_train_cfg(run).env_kwargs
    return ", ".join(f'{k}="{v}"' if isinstance(v, str) else f"{k}={v}" for k, v in kw.items())


def readme(
    scene: str,
    name: str,
    run: str,
    commands: list[str],
    ev: dict,
    sim: dict,
    presets: str = 'gentle=True, action_offset="reference"',
    state_estimation: bool = False,
) -> str:
    f0, rs = ev["frame0"], ev["random_starts"]
    env_id = f"MeshMimic-{scene}-v0" if state_estimation else f"MeshMimic-{scene}-NoStateEst-v0"
    inputs = (
        "(740 inputs, with the torso position against the reference's and the base velocity: "
        "motion capture or a state estimator on the robot"
        if state_estimation
        else "(734 inputs,\nno motion capture needed"
    )
    if f0["success_rate"] == 1.0:
        fell = "reaches the clip's end"
    else:
        fell = f"falls at frame {f0['fall_frame']}"
    if sim["fell"]:
        up = f"{sim['time_up_s']:.2f} s of {sim['duration_s']:.2f} s (then falls)"
    else:
        up = f"the whole clip ({sim['duration_s']:.2f} s)"
    cmds = "\n".join(commands) if commands else f"(run {run})"
    sha = (ev.get("clip_sha256") or "-")[:12]
    table = [
        f"| from frame 0 | {rs['episodes']} random starts (seed 0): success "
        "| mean / median steps | MPKPE (mm) | tracking reward / step |",
        "|---|---|---|---|---|",
        f"| {fell} ({f0['episode_length']:.0f} steps) | {rs['success_rate']:.2g} "
        f"| {rs['episode_length']:.1f} / {rs['median_episode_length']:.0f} "
        f"| {ev['mpkpe_mm']:.0f} | {ev['tracking_reward']:.2f} |",
    ]
    lines = [
        f"# {name}: a {scene} tracking policy bundle for the G1 (issue 16)",
        "",
        "The project's own output: a policy trained here (2 shared CPU cores) on",
        f"`{env_id}` with `{presets}` (the last stage; residual actions on",
        "the reference) and exported with `export_policy` (`benchmarks/export_scene_bundles.py`).",
        "`policy.onnx` holds the actor with its observation normalisation and the residual offset "
        "baked in;",
        "`metadata.json` the joint order, gains, default pose, action scale, observation layout "
        f"{inputs}), clip id and env config (schema 2).",
        "",
        f"**It does not track {scene} yet.** A first result at a tiny CPU budget, committed so "
        "that the",
        "evaluation and the deploy path run on a real terrain policy and later sessions can "
        "fine-tune from it",
        f"(`meshmimic train --init-bundle assets/policies/{name} ...`).",
        "",
        f"## Figures (clip sha256 `{sha}`)",
        "",
        "Play mode, deterministic policy",
        f"(`meshmimic eval --bundle assets/policies/{name} --random-starts 10`):",
        "",
        *table,
        "",
        "Sim2sim, in-process lockstep from frame 0 in the reference state",
        f"(`python benchmarks/sim2sim_survival.py assets/policies/{name} --frames 0 "
        f"--duration {sim['duration_s']:.2f}`;",
        f"torque PD at 500 Hz, 4 ms motor delay, foot friction 0.8): up for {up}.",
        "",
        "## How it was made",
        "",
        "```bash",
        cmds,
        "```",
        "",
        "Training runs are not committed (`runs/` is git-ignored); docs/training.md (issue 16) "
        "has every",
        "stage's samples, wall time and figures. Licence: the motion's source and licence are in",
        f"datasets/{scene}/scene.json.",
        "",
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    from meshmimic_envs.atomic import write_json_atomic, write_text_atomic
    from meshmimic_envs.deploy.export import export_policy
    from meshmimic_envs.train.evaluate import evaluate_bundle

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("pairs", nargs="+", help="SCENE=RUN")
    p.add_argument("--commands", default=None, help="JSON {scene: [command, ...]}")
    p.add_argument("--random-starts", type=int, default=10)
    p.add_argument("--json", default=None, help="write every bundle's figures here")
    p.add_argument("--dry-run", action="store_true", help="export into a temporary folder")
    p.add_argument(
        "--name", default=None, help="bundle folder name (one pair; default <scene>-nostateest)"
    )
    args = p.parse_args(argv)
    if args.name and len(args.pairs) != 1:
        raise SystemExit("--name names the bundle of one SCENE=RUN pair")
    commands = json.loads(Path(args.commands).read_text()) if args.commands else {}
    out_all = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) if args.dry_run else ROOT / "assets" / "policies"
        for pair in args.pairs:
            scene, run = pair.split("=", 1)
            from meshmimic_envs.train.config import load_train_cfg

            state_est = load_train_cfg(run).state_estimation
            name = args.name or f"{scene.lower()}-{'stateest' if state_est else 'nostateest'}"
            folder = root / name
            export_policy(run, None, None, folder)
            deploy = {
                "comment": "meshmimic deploy flags for this bundle: the sim2sim robot starts in "
                f"the reference state of frame 0 of {scene}; see README.md",
                "sim2sim": {
                    "scene": scene,
                    "start_frame": 0,
                    "stand_up": 0.0,
                    "sim_start": "reference",
                },
            }
            write_json_atomic(folder / "deploy.json", deploy)
            ev = evaluate_bundle(folder, random_starts=args.random_starts)
            sim = sim2sim_seconds(folder, scene)
            write_text_atomic(
                folder / "README.md",
                readme(
                    scene, name, run, commands.get(scene, []), ev, sim, presets_of(run), state_est
                ),
            )
            out_all[scene] = {
                "bundle": str(
                    folder.relative_to(root.parent.parent) if not args.dry_run else folder
                ),
                "run": run,
                "eval": {k: v for k, v in ev.items() if k != "per_episode"},
                "per_episode": ev["per_episode"],
                "sim2sim": sim,
            }
            print(
                json.dumps(
                    {
                        "scene": scene,
                        "frame0": ev["frame0"],
                        "random": ev["random_starts"],
                        "sim2sim": sim,
                    }
                ),
                flush=True,
            )
    if args.json:
        write_json_atomic(args.json, out_all)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
