#!/usr/bin/env bash
# Check that the core install (no extras) is enough for the environments: in a fresh venv,
# `pip install <checkout>` (plus pytest), then gymnasium.make, reset, step and an rgb frame of two
# scenes, with none of the extras' packages present, then the env tests.
#
#   scripts/check_core_install.sh [VENV_DIR]     (default: a temporary folder, removed at the end)
#
# Needs PyPI (or pip's configured index) for the core dependencies; the assets come from the cache
# (~/.cache/meshmimic) or are fetched. Prints one line per check and "core install: OK" at the end.
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
venv="${1:-}"
if [ -z "$venv" ]; then
  venv="$(mktemp -d)/venv"
  trap 'rm -rf "$(dirname "$venv")"' EXIT
fi
python3 -m venv "$venv"
py="$venv/bin/python"
"$py" -m pip install --disable-pip-version-check -q "$repo" pytest
echo "installed: $("$py" -m pip list --format=freeze 2>/dev/null | tr '\n' ' ')"
cd "$(mktemp -d)"  # away from the checkout: the installed package (with its datasets) is used
OMP_NUM_THREADS=1 MUJOCO_GL="${MUJOCO_GL:-egl}" "$py" - <<'PY'
import importlib.util
import sys

extras = ["coacd", "manifold3d", "rtree", "qpsolvers", "clarabel", "pyarrow", "torch",
          "stable_baselines3", "onnxruntime", "matplotlib", "imageio"]
present = [m for m in extras if importlib.util.find_spec(m) is not None]
assert not present, f"extras' packages in the core venv: {present}"
print("no extra installed:", ", ".join(extras))

import gymnasium as gym
import numpy as np

import meshmimic_envs  # noqa: F401

print("meshmimic_envs from", meshmimic_envs.__file__)
for scene in ("CB2", "Walk1"):
    env = gym.make(f"MeshMimic-{scene}-v0", render_mode="rgb_array", width=160, height=120)
    obs, info = env.reset(seed=0)
    for _ in range(10):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    frame = env.render()
    assert np.isfinite(reward) and frame.shape == (120, 160, 3) and frame.std() > 1
    print(f"MeshMimic-{scene}-v0: reset, 10 steps, rgb frame: ok (obs {obs['policy'].shape})")
    env.close()
loaded = sorted(m for m in extras if m in sys.modules)
assert not loaded, loaded
PY
echo "env tests against the installed package:"
OMP_NUM_THREADS=1 "$py" -m pytest -q -p no:cacheprovider --rootdir "$repo" -c "$repo/pyproject.toml" \
  "$repo/tests/test_envs.py" "$repo/tests/test_env_step.py"
echo "core install: OK"
