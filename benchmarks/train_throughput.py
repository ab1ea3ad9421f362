"""End-to-end PPO samples/s of ``meshmimic train``: the batched path (the default) against the
``SubprocVecEnv`` path of before, side by side, alternated.

    OMP_NUM_THREADS=1 python benchmarks/train_throughput.py [--scene CB2] [--timesteps 8192]
        [--rounds 3]

Each run builds the SB3 VecEnv and PPO model exactly as ``meshmimic train`` does
(``train.make_vec_env``, ``train.build_model``, its callbacks; no TensorBoard, no evaluation)
and times ``model.learn(timesteps)`` on the wall clock (collection and updates, as SB3's
``time/fps``):

- ``batched``: today's defaults (``TrainCfg()``: ``MeshMimicVectorEnv`` of 16 robots on the
  cores' threads, ``n_steps`` 128, ``batch_size`` 512, the critic on the ``critic`` group, torch's
  fused Adam, ``torch_threads`` as configured);
- ``batched-old-ppo`` (``--paths``): the same batched env with the PPO of before (the critic on
  ``policy`` + ``critic``, SB3's per-tensor Adam), so that the two changes are seen apart;
- suffixes: ``-tK`` the batched path with ``K`` torch threads, ``-nK`` with ``K`` robots and
  ``n_steps`` ``2048 / K`` (``batched-t2-n64``);
- ``subproc``: the defaults before issue 15 (2 ``SubprocVecEnv`` workers, ``n_steps`` 1024,
  ``batch_size`` 512, 1 torch thread, the PPO of before). All collect 2048 transitions per update.

Besides samples/s and the CPU a sample, the time of the PPO updates (``model.train``) a sample.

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

import meshmimic_envs  # noqa: F401  (before torch: OMP_WAIT_POLICY=PASSIVE, see its __init__)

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


def run(
    path: str, scene: str, timesteps: int, torch_threads: int | None
) -> tuple[float, float, float]:
    """Samples/s (wall), CPU ms per sample (this process and the env workers) and update wall ms
    per sample of one ``learn`` on ``path`` (``batched``, ``batched-old-ppo`` or ``subproc``)."""
    import torch

    from meshmimic_envs.train import train as T
    from meshmimic_envs.train.config import PPOCfg, TrainCfg

    path, _, robots = path.partition("-n")  # "batched-n64": 64 robots, n_steps 2048 / 64
    path, _, threads = path.partition("-t")  # "batched-t2": the batched path, 2 torch threads
    if threads:
        torch_threads = int(threads)
    old_ppo = path != "batched"
    fused = T._fused_adam_available
    if old_ppo:  # SB3's own Adam, as before
        T._fused_adam_available = lambda: False
    if path.startswith("batched"):
        cfg = TrainCfg(scenes=(scene,), timesteps=timesteps, tensorboard=False, eval_episodes=0)
        if torch_threads is not None:
            cfg.torch_threads = torch_threads
        if robots:  # the same 2048 transitions an update
            cfg.num_envs, cfg.ppo.n_steps = int(robots), 2048 // int(robots)
        if old_ppo:
            cfg.critic_obs = "policy+critic"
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
            critic_obs="policy+critic",
        )
    torch.set_num_threads(cfg.torch_threads)
    torch.distributions.Distribution.set_default_validate_args(False)
    venv = T.make_vec_env(cfg)
    try:
        model = T.build_model(cfg, venv)
        T._fused_adam_available = fused
        update_s = [0.0]
        train_step = model.train

        def timed_train():
            t = time.perf_counter()
            train_step()
            update_s[0] += time.perf_counter() - t

        model.train = timed_train
        from stable_baselines3.common.logger import configure

        model.set_logger(configure(None, []))
        import tempfile

        callbacks = T._callbacks(cfg, Path(tempfile.mkdtemp()))  # as `meshmimic train`
        t0, c0, w0 = time.perf_counter(), time.process_time(), _worker_cpu_s(venv)
        model.learn(total_timesteps=timesteps, callback=callbacks)
        wall = time.perf_counter() - t0
        cpu = time.process_time() - c0 + _worker_cpu_s(venv) - w0
        n = model.num_timesteps
        return n / wall, 1e3 * cpu / n, 1e3 * update_s[0] / n
    finally:
        T._fused_adam_available = fused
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
    p.add_argument(
        "--paths",
        default="subproc,batched",
        help="of subproc, batched-old-ppo, batched; suffixes -tK: K torch threads (batched-t2), "
        "-nK: K robots with n_steps 2048 / K (batched-t2-n64)",
    )
    args = p.parse_args(argv)
    paths = args.paths.split(",")
    print(
        f"scene {args.scene}, {args.timesteps} timesteps a run, {args.rounds} rounds, "
        f"{len(os.sched_getaffinity(0))} cores, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}"
        f", load average {os.getloadavg()[0]:.1f} (other jobs share these cores)",
        flush=True,
    )
    fps: dict[str, list[float]] = {p: [] for p in paths}
    cpu: dict[str, list[float]] = {p: [] for p in paths}
    upd: dict[str, list[float]] = {p: [] for p in paths}
    for r in range(args.rounds):
        for path in paths if r % 2 == 0 else paths[::-1]:
            f, c, u = run(path, args.scene, args.timesteps, args.torch_threads)
            fps[path].append(f)
            cpu[path].append(c)
            upd[path].append(u)
            print(
                f"round {r}: {path:16s} {f:8.0f} samples/s, {c:.3f} ms CPU a sample, "
                f"updates {u:.3f} ms a sample (wall)",
                flush=True,
            )
    base = paths[0]
    for path in paths:
        med = statistics.median
        line = (
            f"{path:16s} median {med(fps[path]):6.0f} samples/s, CPU {med(cpu[path]):.3f} ms a "
            f"sample (at most {2e3 / med(cpu[path]):.0f} samples/s on 2 idle cores), updates "
            f"{med(upd[path]):.3f} ms a sample"
        )
        if path != base:
            ratios = [a / b for a, b in zip(fps[path], fps[base], strict=True)]
            line += (
                f"; /{base} per round {', '.join(f'{x:.2f}' for x in ratios)}, median "
                f"{med(ratios):.2f}x"
            )
        print(line)
    new = statistics.median(fps[paths[-1]])
    limit = physics_limit(args.scene)
    print(
        f"2-core physics limit (raw mj_step x4, 16 robots, 2 threads): {limit:.0f} steps/s; "
        f"{paths[-1]} training reaches {new / limit:.2f} of it"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
