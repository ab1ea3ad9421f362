"""Headless play, evaluation and ONNX export of a trained checkpoint, through mjlab's own pieces.

mjlab's ``play`` opens an interactive viewer (native or viser) and runs until closed, and its
``evaluate`` reads the motion and checkpoint from W&B; neither fits a script. This runs what they
run -- the task's play config (``load_env_cfg(task, play=True)``), the task's runner loading the
checkpoint (``runner.load``, ``get_inference_policy``), mjlab's tracking metrics
(``mjlab.tasks.tracking.mdp.metrics``) -- headless for a number of episodes, then exports with the
runner's own ``save`` (``MotionTrackingOnPolicyRunner.save`` writes ``<dir>.onnx`` with mjlab's
metadata). It also stores observation/action pairs of the torch policy (``pairs.npz``) so that the
deploy side can check its bundle against them.

    python -m meshmimic_mjlab.play --checkpoint logs/.../model_2.pt --out-dir export/ [--episodes 4]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np


def play(
    checkpoint: str,
    out_dir: str,
    *,
    task: str = "Mjlab-MeshMimic-Tracking-G1",
    episodes: int = 4,
    device: str = "cpu",
) -> dict:
    import torch
    from mjlab.envs import ManagerBasedRlEnv
    from mjlab.rl import MjlabOnPolicyRunner, RslRlVecEnvWrapper
    from mjlab.tasks.registry import load_env_cfg, load_rl_cfg, load_runner_cls
    from mjlab.tasks.tracking.mdp.metrics import compute_ee_position_error, compute_mpkpe

    import meshmimic_mjlab  # noqa: F401  (registers the tasks)

    env_cfg = load_env_cfg(task, play=True)
    agent_cfg = load_rl_cfg(task)
    env_cfg.scene.num_envs = episodes
    motion = env_cfg.commands["motion"]
    env_cfg.episode_length_s = 1e9  # play: the motion's length decides
    env = RslRlVecEnvWrapper(
        ManagerBasedRlEnv(cfg=env_cfg, device=device), clip_actions=agent_cfg.clip_actions
    )
    runner_cls = load_runner_cls(task) or MjlabOnPolicyRunner
    runner = runner_cls(env, asdict(agent_cfg), device=device)
    runner.load(checkpoint, load_cfg={"actor": True}, strict=True, map_location=device)
    policy = runner.get_inference_policy(device=device)
    command = env.unwrapped.command_manager.get_term("motion")
    ee = env_cfg.terminations["ee_body_pos"].params["body_names"]
    frames = int(command.motion.time_step_total)
    obs = env.get_observations()
    alive = torch.ones(episodes, dtype=torch.bool, device=device)
    length = torch.zeros(episodes, device=device)
    mpkpe, ee_err, pairs_obs, pairs_act = [], [], [], []
    t0 = time.perf_counter()
    for _ in range(frames - 1):
        with torch.no_grad():
            actions = policy(obs)
        pairs_obs.append(obs["actor"][0].cpu().numpy())
        pairs_act.append(actions[0].cpu().numpy())
        obs, _, dones, _ = env.step(actions)
        active = alive.clone()
        mpkpe.append(torch.where(active, compute_mpkpe(command), torch.nan))
        ee_err.append(torch.where(active, compute_ee_position_error(command, ee), torch.nan))
        length += active.float()
        alive &= ~dones.bool()
    wall = time.perf_counter() - t0
    dt = env.unwrapped.step_dt
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    runner.save(str(out / "model_play.pt"))  # mjlab's export: <out>/<out.name>.onnx + metadata
    onnx_path = out / f"{out.name}.onnx"
    np.savez(out / "pairs.npz", obs=np.stack(pairs_obs), actions=np.stack(pairs_act))
    m = torch.stack(mpkpe)
    e = torch.stack(ee_err)
    return {
        "task": task,
        "checkpoint": str(checkpoint),
        "motion_file": motion.motion_file,
        "episodes": episodes,
        "motion_frames": frames,
        "success_rate": float(alive.float().mean()),
        "mean_episode_s": float(length.mean() * dt),
        "motion_s": (frames - 1) * dt,
        "mpkpe_m": float(torch.nanmean(m)),
        "ee_pos_error_m": float(torch.nanmean(e)),
        "onnx": str(onnx_path),
        "onnx_exists": onnx_path.is_file(),
        "pairs": str(out / "pairs.npz"),
        "play_steps_per_s": round(episodes * (frames - 1) / wall, 1),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m meshmimic_mjlab.play", description=__doc__)
    p.add_argument("--checkpoint", required=True, help="a model_N.pt from mjlab's train")
    p.add_argument("--out-dir", required=True, help="folder for the ONNX export and pairs.npz")
    p.add_argument("--task", default="Mjlab-MeshMimic-Tracking-G1")
    p.add_argument("--episodes", type=int, default=4, help="parallel episodes from frame 0")
    p.add_argument("--device", default="cpu")
    p.add_argument("--json", default=None, help="also write the summary here")
    args = p.parse_args(argv)
    result = play(
        args.checkpoint, args.out_dir, task=args.task, episodes=args.episodes, device=args.device
    )
    text = json.dumps(result, indent=2)
    if args.json:
        Path(args.json).write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
