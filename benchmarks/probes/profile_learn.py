"""cProfile of model.learn on the default batched path (main thread; pool threads appear as
waits in step_robots)."""

import cProfile
import pstats
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, "benchmarks")
import torch
from stable_baselines3.common.logger import configure

from meshmimic_envs.train import train as T
from meshmimic_envs.train.config import TrainCfg

steps = int(sys.argv[1]) if len(sys.argv) > 1 else 4096
cfg = TrainCfg(scenes=("CB2",), timesteps=steps, tensorboard=False, eval_episodes=0)
torch.set_num_threads(cfg.torch_threads)
torch.distributions.Distribution.set_default_validate_args(False)
venv = T.make_vec_env(cfg)
model = T.build_model(cfg, venv)

model.set_logger(configure(None, []))
cbs = T._callbacks(cfg, Path(tempfile.mkdtemp()))
model.learn(total_timesteps=2048, callback=cbs)  # warm-up
pr = cProfile.Profile()
t = time.perf_counter()
c = time.process_time()
pr.enable()
model.learn(total_timesteps=steps, callback=cbs, reset_num_timesteps=True)
pr.disable()
wall = time.perf_counter() - t
print(
    f"{steps / wall:.0f} samples/s, CPU {1e3 * (time.process_time() - c) / steps:.3f} ms a sample"
)
st = pstats.Stats(pr)
st.sort_stats("cumulative").print_stats(45)
st.sort_stats("tottime").print_stats(30)
venv.close()
