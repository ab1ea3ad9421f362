"""PPO update alone (model.train on one filled rollout buffer of 2048), 1 vs 2 torch threads,
alternated in one process; wall and CPU ms a sample. OMP_WAIT_POLICY as in the environment
(import meshmimic_envs sets PASSIVE unless set)."""

import os
import statistics
import sys
import time

import torch
from stable_baselines3.common.logger import configure

import meshmimic_envs  # noqa: F401
from meshmimic_envs.train import train as T
from meshmimic_envs.train.config import TrainCfg

print("OMP_WAIT_POLICY", os.environ.get("OMP_WAIT_POLICY"), "load", os.getloadavg()[0])
cfg = TrainCfg(scenes=("CB2",), timesteps=2048, tensorboard=False, eval_episodes=0)
torch.set_num_threads(1)
torch.distributions.Distribution.set_default_validate_args(False)
venv = T.make_vec_env(cfg)
model = T.build_model(cfg, venv)

model.set_logger(configure(None, []))
model.learn(total_timesteps=2048)  # fills the buffer
venv.close()
res = {1: [], 2: []}
cpu = {1: [], 2: []}
state = {k: v.clone() for k, v in model.policy.state_dict().items()}
for rep in range(int(sys.argv[1]) if len(sys.argv) > 1 else 6):
    for k in (1, 2) if rep % 2 == 0 else (2, 1):
        model.policy.load_state_dict(state)
        torch.set_num_threads(k)
        t, c = time.perf_counter(), time.process_time()
        model.train()
        res[k].append((time.perf_counter() - t) / 2048 * 1e3)
        cpu[k].append((time.process_time() - c) / 2048 * 1e3)
for k in (1, 2):
    print(
        f"{k} threads: update {statistics.median(res[k]):.3f} ms a sample "
        f"(wall; runs {', '.join(f'{x:.2f}' for x in res[k])}), CPU {statistics.median(cpu[k]):.3f}"
    )
print(f"1 / 2 threads, wall: {statistics.median(res[1]) / statistics.median(res[2]):.2f}x")
