"""End-to-end PPO samples/s of ``meshmimic train``: the batched path (the default) against the
``SubprocVecEnv`` path of before, side by side, alternated.

    OMP_NUM_THREADS=1 python benchmarks/train_throughput.py [--scene CB2] [--timesteps 8192]
        [--rounds 3]

Each run builds the SB3 VecEnv and PPO model exactly as ``meshmimic train`` does
(``train.make_vec_env``, ``train.build_model``, its callbacks; no TensorBoard, no evaluation)
and times ``model.learn(timesteps)`` on the wall clock (collection and updates, as SB3's
``time/fps``):

- ``batched``: today's defaults (``TrainCfg()``: ``MeshMimicVectorEnv`` of 16 robots on the
  cores' threads, ``n_steps`` 128, ``batch_size`` 512, ``torch_threads`` as configured);
- ``subproc``: the defaults before issue 15 (2 ``SubprocVecEnv`` workers, ``n_steps`` 1024,
  ``batch_size`` 512, 1 torch thread). Both collect 2048 transitions per update.

The runs alternate (``subproc``, ``batched``, then ``batched``, ``subproc``, ...) so that load
changes on a shared machine hit both; medians and the per-round ratio are printed, and the CPU
time a sample of each path (this process with its threads, plus the ``SubprocVecEnv`` workers
read from ``/proc``): on a machine other jobs load, the wall clock mostly measures the share of
the cores a path gets, the CPU time what it costs. Last, the
2-core physics limit: raw ``mj_step x 4`` of 16 robots on 2 threads on recorded states
(``benchmarks/env_step.py``'s ``RawBatch``), and the fraction of it the batched path reaches.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))


def _worker_cpu_s(venv) -> float:
    """CPU seconds so far of ``venv``'s worker processes (SB3's ``SubprocVecEnv``; 0 without)."""
    while hasattr(venv, "venv"):
        venv = venv.venv
    total = 0.0
    tick = os.sysconf("SC_CLK_TCK")
    for proc in getattr(venv, "processes", ()):
        with open(f"/proc/{proc.pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        total += (int(fields[11]) + int(fields[12])) / tick  # utime + stime
    return total


def run(path: str, scene: str, timesteps: int, torch_threads: int | None) -> tuple[float, float]:
    """Samples/s (wall) and CPU ms per sample (this process and the env workers) of one
    ``learn`` on ``path`` (``batched`` or ``subproc``)."""
    import torch

    from meshmimic_envs.train import train as T
    from meshmimic_envs.train.config import PPOCfg, TrainCfg

    if path == "batched":
        cfg = TrainCfg(scenes=(scene,), timesteps=timesteps, tensorboard=False, eval_episodes=0)
        if torch_threads is not None:
            cfg.torch_threads = torch_threads
    else:
        cfg = TrainCfg(
            scenes=(scene,),
            timesteps=timesteps,
            tensorboard=False,
            eval_episodes=0,
            num_envs=2,
            vec_env="subproc",
            torch_threads=1,
            ppo=PPOCfg(n_steps=1024),
        )
    torch.set_num_threads(cfg.torch_threads)
    torch.distributions.Distribution.set_default_validate_args(False)
    venv = T.make_vec_env(cfg)
    try:
        model = T.build_model(cfg, venv)
        from stable_baselines3.common.logger import configure

        model.set_logger(configure(None, []))
        import tempfile

        callbacks = T._callbacks(cfg, Path(tempfile.mkdtemp()))  # as `meshmimic train`
        t0, c0, w0 = time.perf_counter(), time.process_time(), _worker_cpu_s(venv)
        model.learn(total_timesteps=timesteps, callback=callbacks)
        wall = time.perf_counter() - t0
        cpu = time.process_time() - c0 + _worker_cpu_s(venv) - w0
        return model.num_timesteps / wall, 1e3 * cpu / model.num_timesteps
    finally:
        venv.close()


def physics_limit(scene: str, robots: int = 16, threads: int = 2, steps: int = 60) -> float:
    """Raw threaded ``mj_step x 4`` steps/s of ``robots`` robots on recorded states."""
    from env_step import RawBatch, record_batch

    from meshmimic_envs.envs.vector import MeshMimicVectorEnv

    venv = MeshMimicVectorEnv(robots, scene=scene, threads=threads)
    acts = (0.3 * np.random.default_rng(0).standard_normal((steps, robots, 29))).astype(np.float32)
    states = record_batch(venv, acts)
    raw = RawBatch(venv, threads)
    seconds = 0.0
    for st in states:
        raw.write(st)
        t0 = time.perf_counter()
        raw.step()
        seconds += time.perf_counter() - t0
    raw.close()
    venv.close()
    return robots * steps / seconds


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scene", default="CB2")
    p.add_argument("--timesteps", type=int, default=8192)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--torch-threads", type=int, default=None, help="batched path (default: cfg)")
    args = p.parse_args(argv)
    print(
        f"scene {args.scene}, {args.timesteps} timesteps a run, {args.rounds} rounds, "
        f"{len(os.sched_getaffinity(0))} cores, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}"
        f", load average {os.getloadavg()[0]:.1f} (other jobs share these cores)",
        flush=True,
    )
    fps: dict[str, list[float]] = {"subproc": [], "batched": []}
    cpu: dict[str, list[float]] = {"subproc": [], "batched": []}
    for r in range(args.rounds):
        order = ("subproc", "batched") if r % 2 == 0 else ("batched", "subproc")
        for path in order:
            f, c = run(path, args.scene, args.timesteps, args.torch_threads)
            fps[path].append(f)
            cpu[path].append(c)
            print(f"round {r}: {path:8s} {f:8.0f} samples/s, {c:.3f} ms CPU a sample", flush=True)
    ratios = [b / s for b, s in zip(fps["batched"], fps["subproc"], strict=True)]
    new, old = statistics.median(fps["batched"]), statistics.median(fps["subproc"])
    print(f"median samples/s: subproc (before) {old:.0f}, batched (default) {new:.0f}")
    print(
        f"ratio batched/subproc per round: {', '.join(f'{x:.2f}' for x in ratios)}; "
        f"median {statistics.median(ratios):.2f}x"
    )
    c_new, c_old = statistics.median(cpu["batched"]), statistics.median(cpu["subproc"])
    print(
        f"median CPU a sample (all processes): subproc {c_old:.3f} ms, batched {c_new:.3f} ms "
        f"({c_old / c_new:.2f}x less); on 2 idle cores that is at most "
        f"{2e3 / c_new:.0f} samples/s batched, {2e3 / c_old:.0f} subproc"
    )
    limit = physics_limit(args.scene)
    print(
        f"2-core physics limit (raw mj_step x4, 16 robots, 2 threads): {limit:.0f} steps/s; "
        f"batched training reaches {new / limit:.2f} of it"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
