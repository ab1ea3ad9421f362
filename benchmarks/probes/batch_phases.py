"""Where a batched step's CPU goes: thread CPU time of each robot's phases, N robots on T threads.

    OMP_NUM_THREADS=1 PYTHONPATH=$PWD python benchmarks/probes/batch_phases.py 16 1 [STEPS]

Wraps the compiled robot step's calls (``envs/robot_step.py``: MuJoCo and the MDP, per chunk),
each robot's ``_advance`` (MuJoCo), ``_mdp_step`` (the one-call MDP with its noise draw), both
only on the Python path (a push due, or ``MESHMIMIC_COMPILED_STEP=0``), ``_physics_half`` and
``reset`` with thread-CPU clocks (one thread, T = 1, gives clean per-phase
figures; with T > 1 the clocks' lock adds hand-offs), runs STEPS batch steps of small random
actions and prints microseconds a robot-step, then raw ``mj_step x 4`` of the same robots' states
in a hot loop."""

import sys
import threading
import time

import mujoco
import numpy as np

from meshmimic_envs.envs.vector import MeshMimicVectorEnv

N, T = int(sys.argv[1]), int(sys.argv[2])
STEPS = int(sys.argv[3]) if len(sys.argv) > 3 else 60
venv = MeshMimicVectorEnv(N, threads=T, scene="CB2")
acc: dict[str, float] = {}
lock = threading.Lock()


def clock(env, name, key):
    meth = getattr(env, name)

    def wrapped(*a, **k):
        t0 = time.thread_time()
        out = meth(*a, **k)
        dt = time.thread_time() - t0
        with lock:
            acc[key] = acc.get(key, 0.0) + dt
        return out

    setattr(env, name, wrapped)


if getattr(venv, "_ptr", None) is not None:  # the compiled robot step: its calls, per chunk
    from meshmimic_envs.envs import robot_step

    call = robot_step.step_robots

    def compiled(*a):
        t0 = time.thread_time()
        out = call(*a)
        dt = time.thread_time() - t0
        with lock:
            acc["compiled step (MuJoCo + MDP)"] = acc.get("compiled step (MuJoCo + MDP)", 0) + dt
        return out

    robot_step.step_robots = compiled
for e in venv.envs:
    clock(e, "_advance", "MuJoCo (_advance)")
    clock(e, "_mdp_step", "MDP (_mdp_step: draw + compiled call)")
    clock(e, "_physics_half", "_physics_half (with _advance)")
    clock(e, "reset", "resets")
rng = np.random.default_rng(0)
acts = (0.3 * rng.standard_normal((STEPS, N, 29))).astype(np.float32)
venv.reset(seed=0)
for a in acts[:10]:
    venv.step(a)
acc.clear()
wall = pcpu = 0.0
for a in acts:
    t0, p0 = time.perf_counter(), time.process_time()
    venv.step(a)
    wall += time.perf_counter() - t0
    pcpu += time.process_time() - p0
rs = STEPS * N
print(f"N={N} T={T}: {wall / STEPS * 1e3:.2f} ms a step, CPU {pcpu / rs * 1e6:.1f} us a robot-step")
for k, v in sorted(acc.items()):
    print(f"  {k:40s}{v / rs * 1e6:8.1f} us a robot-step")
glue = acc.get("_physics_half (with _advance)", 0) - acc.get("MuJoCo (_advance)", 0)
rest = (
    pcpu
    - acc.get("_physics_half (with _advance)", 0)
    - acc.get("MDP (_mdp_step: draw + compiled call)", 0)
    - acc.get("compiled step (MuJoCo + MDP)", 0)
    - acc.get("resets", 0)
)
print(f"  {'Python around the physics (pushes)':40s}{glue / rs * 1e6:8.1f}")
print(f"  {'the rest (info, bookkeeping, Python loop)':40s}{rest / rs * 1e6:8.1f}")
ds = [mujoco.MjData(e.model) for e in venv.envs]
for d, e in zip(ds, venv.envs, strict=True):
    mujoco.mj_copyData(d, e.model, e.data)
t0 = time.thread_time()
for _ in range(10):
    for d, e in zip(ds, venv.envs, strict=True):
        mujoco.mj_step(e.model, d, 4)
raw_us = (time.thread_time() - t0) / (10 * N) * 1e6
print(f"  raw mj_step x4, same states, hot loop: {raw_us:.1f} us")
venv.close()
