#!/usr/bin/env bash
# Train CB2 with mjlab on one GPU for a fixed number of iterations, then print samples/s and the
# evaluation figures (docs/training.md, "GPU training with mjlab"). Run from the repository root on a
# machine with an NVIDIA GPU:
#
#   bash scripts/gpu_check.sh [WORKDIR]         # default WORKDIR: /tmp/meshmimic-gpu-check
#
# Environment: ENVS (4096), ITERS (500), EVAL_EPISODES (1024), SCENE (CB2), PYTHON (python, the
# meshmimic-envs venv, for the export), VENV (.venv-mjlab-gpu: mjlab with its CUDA torch; made if
# missing). Not run yet: no accelerator was lent to the session that wrote it.
set -euo pipefail

ROOT=$(cd "$(dirname "$0")/.." && pwd)
WORK=${1:-/tmp/meshmimic-gpu-check}
ENVS=${ENVS:-4096}
ITERS=${ITERS:-500}
EVAL_EPISODES=${EVAL_EPISODES:-1024}
SCENE=${SCENE:-CB2}
PY=${PYTHON:-python}
VENV=${VENV:-$ROOT/.venv-mjlab-gpu}
export MJLAB_WARP_QUIET=1 PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}"
mkdir -p "$WORK"
cd "$ROOT"
step() { printf '\n== %s (%s)\n' "$1" "$(date -u +%H:%M:%S)"; }

step "0. GPU"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader

step "1. venv $VENV (mjlab==1.6.0 with its CUDA torch)"
if ! "$VENV/bin/python" -c "import mjlab, meshmimic_mjlab" 2>/dev/null; then
  [ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
  "$VENV/bin/pip" install -q mjlab==1.6.0
  "$VENV/bin/pip" install -q -e integrations/mjlab
fi
"$VENV/bin/python" -c "import torch; assert torch.cuda.is_available(), 'no CUDA torch'; print(torch.__version__, torch.cuda.get_device_name(0))"

step "2. export $SCENE"
"$PY" -m meshmimic_envs.cli export mjlab --scene "$SCENE" --out "$WORK/$SCENE-mjlab" --overwrite
export MESHMIMIC_MJLAB_SCENE="$WORK/$SCENE-mjlab"

step "3. mjlab train: $ENVS envs x 24 steps, $ITERS iterations (BeyondMimic's PPO settings)"
rm -rf "$WORK/logs"
T0=$(date +%s)
(cd "$WORK" && "$VENV/bin/train" Mjlab-MeshMimic-Tracking-G1 --gpu-ids "[0]" \
  --env.scene.num-envs "$ENVS" --agent.max-iterations "$ITERS" --agent.save-interval 1000000 \
  --agent.logger tensorboard --log-root "$WORK/logs") > "$WORK/train.log" 2>&1 \
  || { tail -40 "$WORK/train.log"; exit 1; }
T1=$(date +%s)
CKPT=$(ls -t "$WORK"/logs/meshmimic_g1_tracking/*/model_*.pt | head -1)

step "4. evaluation: $EVAL_EPISODES episodes from frame 0 (play config, headless) + ONNX export"
"$VENV/bin/python" -m meshmimic_mjlab.play --checkpoint "$CKPT" --out-dir "$WORK/export" \
  --episodes "$EVAL_EPISODES" --device cuda:0 --json "$WORK/eval.json" > "$WORK/eval.log" 2>&1 \
  || { tail -40 "$WORK/eval.log"; exit 1; }

step "5. figures"
"$PY" - "$WORK" "$ENVS" "$ITERS" "$((T1 - T0))" <<'EOF'
import json, re, statistics, sys
work, envs, iters, wall = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
text = re.sub(r"\x1b\[[0-9;]*m", "", open(f"{work}/train.log").read())
sps = [float(x) for x in re.findall(r"Steps per second:\s*([0-9.]+)", text)]
rew = [float(x) for x in re.findall(r"Mean reward:\s*(-?[0-9.]+)", text)]
ep = [float(x) for x in re.findall(r"Mean episode length:\s*([0-9.]+)", text)]
ev = json.load(open(f"{work}/eval.json"))
out = {
    "envs": envs,
    "iterations": iters,
    "train_wall_s": wall,
    "samples_per_s_median": statistics.median(sps[1:] or sps),
    "samples": envs * 24 * iters,
    "mean_reward_first_last": [rew[0], rew[-1]] if rew else None,
    "mean_episode_length_steps_last": ep[-1] if ep else None,
    "eval": {k: ev[k] for k in ("episodes", "success_rate", "mean_episode_s", "motion_s", "mpkpe_m",
                                "ee_pos_error_m")},
    "onnx": ev["onnx"],
}
json.dump(out, open(f"{work}/gpu_check.json", "w"), indent=2)
print(json.dumps(out, indent=2))
EOF
