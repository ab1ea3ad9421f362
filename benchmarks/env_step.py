"""MeshMimicEnv step throughput against raw ``mj_step`` on the same compiled model and states.

    OMP_NUM_THREADS=1 python benchmarks/env_step.py [--scene NAME | --scene-dir DIR] [--steps 1500]

1. One env (training settings: noise and randomisation on) runs ``--steps`` control steps with small
   random actions, resetting when an episode ends; every pre-step state (qpos, qvel, ctrl, time) is
   recorded.
2. The same seeded run is timed (``env.step`` calls only; resets apart) and, in alternating blocks
   of 25 steps, raw MuJoCo: each recorded state is written into a second ``MjData`` of the same
   compiled model and only ``mj_step(model, data, 4)`` is timed (4 substeps = one control step).
   Times are the thread's CPU time (``time.thread_time``), so that waiting for a core that other
   jobs hold is not counted. This runs ``--rounds`` times; medians are printed with the ratio
   raw_time / env_time (1.0: the env adds nothing; issue 6 asked >= 0.8, issue 15 >= 0.85). The
   raw steps run with the env model's substep options (MuJoCo's sensor stage off, as in the env's
   substeps: the env evaluates its sensors once per control step, inside its own time). A last
   pass times the phases of ``env.step`` apart (thread CPU time around ``MeshMimicEnv._advance``,
   ``_read_step`` and ``_observe``; the clocks add about 2 us a step to that pass).
3. Wall-clock throughput of gymnasium ``AsyncVectorEnv`` with 1 and 2 worker processes next to the
   single in-process env.
4. The batched env (``MeshMimicVectorEnv``, ``--batch 1,4,16,64`` robots on ``--threads`` worker
   threads) against raw threaded physics of the same robots on the same states with the same
   threads: the batch runs ``--batch-steps`` seeded steps (small random actions, Gymnasium's
   next-step autoreset) recording each robot's pre-step state; then, in alternating blocks of 10
   steps, the batch's ``step`` and raw ``mj_step(model_i, data_i, 4)`` of every robot on the
   same thread split (each robot's recorded state written into its own ``MjData`` beforehand,
   outside the clock), each step timed on the wall clock. Ratio of the median raw step to the
   median batch step per round, median of ``--rounds`` (goal at 16 robots on 2 threads: >=
   0.85); also the ratio of the process CPU time of the two sides (all threads). At a robot's
   autoreset step the batch resets it where the raw side steps its last state.

Without ``--scene``/``--scene-dir`` a test scene is built in a temp folder (the G1 squatting beside
a box)."""

from __future__ import annotations

import argparse
import functools
import os
import statistics
import sys
import tempfile
import time

import mujoco
import numpy as np


def make_env(scene, scene_dir, **kw):
    from meshmimic_envs.envs.tracking import MeshMimicEnv

    return MeshMimicEnv(scene=scene, scene_dir=scene_dir, **kw)


def actions(n: int, seed: int = 0) -> np.ndarray:
    return (0.3 * np.random.default_rng(seed).standard_normal((n, 29))).astype(np.float32)


def record(env, acts):
    states = []
    env.reset(seed=0)
    d = env.data
    for a in acts:
        qpos, qvel, t = d.qpos.copy(), d.qvel.copy(), d.time
        _, _, term, trunc, _ = env.step(a)
        states.append((qpos, qvel, d.ctrl.copy(), t))
        if term or trunc:
            env.reset()
    return states


class _Clock:
    """Wraps the method ``name`` of ``env`` and adds up its thread CPU time (``seconds``)."""

    def __init__(self, env, name: str):
        self.env, self.name, self.method, self.seconds = env, name, getattr(env, name), 0.0
        setattr(env, name, self)

    def __call__(self):
        t0 = time.thread_time()
        out = self.method()
        self.seconds += time.thread_time() - t0
        return out

    def remove(self):
        delattr(self.env, self.name)  # the class's method again


def time_phases_compiled(env, acts) -> dict[str, float]:
    """:func:`time_phases` of an env whose step runs compiled (``envs/robot_step.py``): the one
    call (MuJoCo and the MDP) and the rest of ``env.step``."""
    from meshmimic_envs.envs import robot_step

    call, spent = robot_step.step_robots, [0.0]

    def clocked(*args):
        t0 = time.thread_time()
        out = call(*args)
        spent[0] += time.thread_time() - t0
        return out

    robot_step.step_robots = clocked
    try:
        env.reset(seed=0)
        total = 0.0
        pc = time.thread_time
        for a in acts:
            t0 = pc()
            _, _, term, trunc, _ = env.step(a)
            total += pc() - t0
            if term or trunc:
                kept = spent[0]
                env.reset()
                spent[0] = kept
    finally:
        robot_step.step_robots = call
    n = len(acts)
    return {
        "one compiled call (MuJoCo with the readout sensors, the MDP)": spent[0] / n,
        "the rest (action check, info, observation dict)": (total - spent[0]) / n,
        "step total": total / n,
    }


def time_phases(env, acts) -> dict[str, float]:
    """Seconds per step in each phase of ``env.step`` (one pass over ``acts``, resets apart)."""
    if getattr(env, "_compiled", None) is not None:
        return time_phases_compiled(env, acts)
    names = ("_advance", "_read_step", "_observe")
    clocks = {n: _Clock(env, n) for n in names}
    env.reset(seed=0)
    total = 0.0
    pc = time.thread_time
    for a in acts:
        t0 = pc()
        _, _, term, trunc, _ = env.step(a)
        total += pc() - t0
        if term or trunc:
            kept = {n: c.seconds for n, c in clocks.items()}
            env.reset()  # its forward, _read_step and _observe do not count
            for n, c in clocks.items():
                c.seconds = kept[n]
    for c in clocks.values():
        c.remove()
    sec = {n: c.seconds / len(acts) for n, c in clocks.items()}
    return {
        "MuJoCo (mj_step2, mj_step, mj_step1, readout and contact sensors)": sec["_advance"],
        "_read_step (readout floats, re-anchoring, torso frame, errors)": sec["_read_step"],
        "rewards, terminations, info": total / len(acts)
        - sec["_advance"]
        - sec["_read_step"]
        - sec["_observe"],
        "_observe (13 terms, concatenate, policy gather, noise)": sec["_observe"],
        "step total": total / len(acts),
    }


def time_interleaved(env, acts, states, block: int = 25):
    """Seconds in ``env.step``, in its physics part, in raw ``mj_step`` (same states, a second
    MjData of the same model) and in resets, alternating blocks of ``block`` steps so that load
    changes on a shared machine hit both."""
    m, n = env.model, env.cfg.decimation
    raw = mujoco.MjData(m)
    env.reset(seed=0)
    step_s = raw_s = reset_s = 0.0
    resets = 0
    pc = time.thread_time  # CPU time of this thread: waiting for a shared core is not counted
    for lo in range(0, len(acts), block):
        for a in acts[lo : lo + block]:
            t0 = pc()
            _, _, term, trunc, _ = env.step(a)
            step_s += pc() - t0
            if term or trunc:
                t0 = pc()
                env.reset()
                reset_s += pc() - t0
                resets += 1
        for qpos, qvel, ctrl, t in states[lo : lo + block]:
            raw.qpos[:], raw.qvel[:], raw.ctrl[:], raw.time = qpos, qvel, ctrl, t
            t0 = pc()
            mujoco.mj_step(m, raw, n)
            raw_s += pc() - t0
    return step_s, raw_s, reset_s, resets


def single_throughput(env, steps: int) -> float:
    """Wall-clock steps/s of one in-process env (the baseline of the vector figures)."""
    env.reset(seed=0)
    acts = actions(steps)
    t0 = time.perf_counter()
    for a in acts:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


def vector_throughput(fn, workers: int, steps: int) -> float:
    import gymnasium as gym

    vec = gym.vector.AsyncVectorEnv([fn] * workers)
    try:
        vec.reset(seed=0)
        acts = actions(steps * workers).reshape(steps, workers, 29)
        for a in acts[:20]:
            vec.step(a)
        t0 = time.perf_counter()
        for a in acts:
            vec.step(a)
        return steps * workers / (time.perf_counter() - t0)
    finally:
        vec.close()


class RawBatch:
    """Raw threaded physics: ``mj_step(model_i, data_i, decimation)`` of every robot, robot ``i``
    on worker ``i % threads`` (the batched env's split)."""

    def __init__(self, venv, threads: int):
        from concurrent.futures import ThreadPoolExecutor

        # robots share their worker's model (envs/simulation.py): the raw side steps each robot on
        # it as it is, with the randomised friction and CoM of the robot bound there last
        self.models = [e.model for e in venv.envs]
        self.datas = [mujoco.MjData(m) for m in self.models]
        self.n = venv.envs[0].cfg.decimation
        n = len(self.models)
        self.chunks = [list(range(k, n, threads)) for k in range(min(threads, n))]
        # as the batch: the calling thread runs the first chunk, the pool the others
        k = len(self.chunks)
        self.pool = ThreadPoolExecutor(k - 1) if k > 1 else None

    def _run(self, chunk):
        for i in chunk:
            mujoco.mj_step(self.models[i], self.datas[i], self.n)

    def write(self, states) -> None:
        for d, (qpos, qvel, ctrl, warm, t) in zip(self.datas, states, strict=True):
            d.qpos[:], d.qvel[:], d.ctrl[:], d.qacc_warmstart[:], d.time = qpos, qvel, ctrl, warm, t

    def step(self) -> None:
        futures = [self.pool.submit(self._run, c) for c in self.chunks[1:]] if self.pool else []
        self._run(self.chunks[0])
        for f in futures:
            f.result()

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown()


def record_batch(venv, acts):
    """Every robot's pre-step state at each step of a seeded run of the batched env."""
    venv.reset(seed=0)
    states = []
    for a in acts:
        states.append(
            [
                (d.qpos.copy(), d.qvel.copy(), d.ctrl.copy(), d.qacc_warmstart.copy(), d.time)
                for d in (e.data for e in venv.envs)
            ]
        )
        venv.step(a)
    return states


def time_batch(venv, raw, acts, states, block: int = 10):
    """Per-step wall seconds of the batch's steps and of raw threaded physics on the same states,
    alternating blocks of ``block`` steps, and the process CPU seconds of each side (all
    threads). Per-step times, so that a median skips the steps during which a loaded machine
    took the cores away (a block's sum is mostly such waits there)."""
    pc, cpu = time.perf_counter, time.process_time
    venv.reset(seed=0)
    env_w, raw_w = [], []
    env_c = raw_c = 0.0
    for lo in range(0, len(acts), block):
        for a in acts[lo : lo + block]:
            t0, c0 = pc(), cpu()
            venv.step(a)
            env_w.append(pc() - t0)
            env_c += cpu() - c0
        for st in states[lo : lo + block]:
            raw.write(st)
            t0, c0 = pc(), cpu()
            raw.step()
            raw_w.append(pc() - t0)
            raw_c += cpu() - c0
    return env_w, raw_w, env_c, raw_c


def batch_table(scene, scene_dir, sizes, threads: int, steps: int, rounds: int) -> list[dict]:
    """Rows of part 4 (module docstring), printed as they come."""
    from meshmimic_envs.envs.vector import MeshMimicVectorEnv

    kw = {"scene": scene} if scene else {"scene_dir": scene_dir}
    print(
        f"batched env vs raw threaded physics, {threads} threads, {steps} steps, wall clock "
        "(median step) and CPU time:"
    )
    print(
        f"{'robots':>8s}{'raw steps/s':>14s}{'batch steps/s':>15s}{'ratio':>8s}"
        f"{'CPU ratio':>11s}  (wall ratio per round)"
    )
    rows = []
    for n in sizes:
        venv = MeshMimicVectorEnv(n, threads=threads, **kw)
        acts = (0.3 * np.random.default_rng(n).standard_normal((steps, n, 29))).astype(np.float32)
        states = record_batch(venv, acts)
        raw = RawBatch(venv, threads)
        env_s, raw_s, cpu_ratios = [], [], []
        for _ in range(rounds):
            e, r, ec, rc = time_batch(venv, raw, acts, states)
            env_s.append(steps * statistics.median(e))  # per-step medians, as seconds a run
            raw_s.append(steps * statistics.median(r))
            cpu_ratios.append(rc / ec)
        ratios = [r / e for r, e in zip(raw_s, env_s, strict=True)]
        row = {
            "robots": n,
            "raw": n * steps / statistics.median(raw_s),
            "batch": n * steps / statistics.median(env_s),
            "ratio": statistics.median(ratios),
            "cpu_ratio": statistics.median(cpu_ratios),
        }
        rows.append(row)
        shown = ", ".join(f"{x:.2f}" for x in ratios)
        print(
            f"{n:8d}{row['raw']:14.0f}{row['batch']:15.0f}{row['ratio']:8.3f}"
            f"{row['cpu_ratio']:11.3f}  ({shown})",
            flush=True,
        )
        raw.close()
        venv.close()
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scene", default=None)
    p.add_argument("--scene-dir", default=None)
    p.add_argument("--steps", type=int, default=1500)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--vec-steps", type=int, default=400)
    p.add_argument("--no-vector", action="store_true")
    p.add_argument("--batch", default="1,4,16,64", help="robots of the batched env (0: skip)")
    p.add_argument("--threads", type=int, default=2, help="worker threads of the batch")
    p.add_argument("--batch-steps", type=int, default=100)
    p.add_argument("--only-batch", action="store_true", help="part 4 only")
    args = p.parse_args(argv)
    if args.scene is None and args.scene_dir is None:
        from meshmimic_envs.envs.testing import make_test_scene

        args.scene_dir = str(
            make_test_scene(
                os.path.join(tempfile.mkdtemp(), "BenchSquat"), motion="squat", seconds=4.0
            )
        )
    print(
        f"mujoco {mujoco.__version__}, python {sys.version.split()[0]}, "
        f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}, {os.cpu_count()} cores, "
        f"load average {os.getloadavg()[0]:.1f} (other jobs share these cores)"
    )
    print(f"scene {args.scene or args.scene_dir}")
    sizes = [int(x) for x in args.batch.split(",") if int(x) > 0]
    if args.only_batch:
        batch_table(args.scene, args.scene_dir, sizes, args.threads, args.batch_steps, args.rounds)
        return 0
    env = make_env(args.scene, args.scene_dir)
    acts = actions(args.steps)
    states = record(env, acts)
    env_s, raw_s, reset_s, resets = [], [], [], 0
    for _ in range(args.rounds):
        s, r, rs, resets = time_interleaved(env, acts, states)
        env_s.append(s)
        raw_s.append(r)
        reset_s.append(rs)
    env_t, raw_t = statistics.median(env_s), statistics.median(raw_s)
    n = args.steps
    print(f"{'':34s}{'steps/s':>10s}{'us/step':>10s}")
    print(f"{'raw mj_step x4 (same states)':34s}{n / raw_t:10.0f}{raw_t / n * 1e6:10.1f}")
    print(f"{'MeshMimicEnv.step':34s}{n / env_t:10.0f}{env_t / n * 1e6:10.1f}")
    print(
        f"ratio raw/env time: {raw_t / env_t:.3f}  (goal >= 0.85, issue 15); env overhead "
        f"{(env_t - raw_t) / n * 1e6:.1f} us/step; {resets} resets per run, "
        f"{statistics.median(reset_s) / max(resets, 1) * 1e3:.2f} ms each"
    )
    print("phases of env.step (us/step, one more pass with clocks):")
    for name, sec in time_phases(env, acts).items():
        print(f"  {name:66s}{sec * 1e6:8.1f}")
    if not args.no_vector:
        fn = functools.partial(make_env, args.scene, args.scene_dir)
        single = single_throughput(env, args.vec_steps)
        one = vector_throughput(fn, 1, args.vec_steps)
        two = vector_throughput(fn, 2, args.vec_steps)
        print("wall-clock throughput (env steps/s, all workers together):")
        print(f"{'single env in-process':34s}{single:10.0f}")
        print(f"{'AsyncVectorEnv, 1 worker':34s}{one:10.0f}")
        label = "AsyncVectorEnv, 2 workers"
        print(f"{label:34s}{two:10.0f}   (2 workers / 1 worker: {two / one:.2f}x)")
    if sizes:
        batch_table(args.scene, args.scene_dir, sizes, args.threads, args.batch_steps, args.rounds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
