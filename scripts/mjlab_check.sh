#!/usr/bin/env bash
# The mjlab path, end to end, on CPU (issue 17). Run from the repository root:
#
#   bash scripts/mjlab_check.sh [WORKDIR]        # default WORKDIR: /tmp/meshmimic-mjlab-check
#
# 1. makes .venv-mjlab (a CPU torch 2.13.0 FIRST, else mjlab's dependencies pull a CUDA build; then
#    mjlab==1.6.0 with torch pinned; then `pip install -e integrations/mjlab`), or reuses it;
# 2. `meshmimic export mjlab --scene CB2` (in this venv: the core package, mujoco>=4);
# 3. mjlab's own `train` on Mjlab-MeshMimic-Tracking-G1, CPU (--gpu-ids None), $ENVS envs,
#    $ITERS iterations;
# 4. headless play + mjlab's ONNX export of the last checkpoint (python -m meshmimic_mjlab.play);
# 5. the ONNX as a policy bundle (meshmimic_envs.deploy.mjlab_policy), checked against the torch
#    policy's actions, run by `meshmimic deploy --backend sim2sim` on CB2's terrain;
# 6. a kinematic replay of CB2's reference in the mjlab scene and in MeshMimic-CB2-v0: the same
#    contacts at the same heights (1 mm);
# 7. samples/s: mjlab's train (rsl_rl "Steps per second") beside `meshmimic train --scene CB2`.
# It fails (non-zero) when a step fails or a check is off. The first mjlab build compiles MuJoCo
# Warp's kernels (minutes on a loaded 2-core machine; cached in ~/.cache/warp afterwards).
# Environment: ENVS (8), ITERS (3), OURS_STEPS (4096: `meshmimic train` timesteps), PYTHON (python),
# VENV (.venv-mjlab), DOMAIN (17: the sim2sim's DDS domain).
set -euo pipefail

ROOT=$(cd "$(dirname "$0")/.." && pwd)
WORK=${1:-/tmp/meshmimic-mjlab-check}
ENVS=${ENVS:-8}
ITERS=${ITERS:-3}
OURS_STEPS=${OURS_STEPS:-4096}
PY=${PYTHON:-python}
VENV=${VENV:-$ROOT/.venv-mjlab}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} MJLAB_WARP_QUIET=1 PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}"
mkdir -p "$WORK"
cd "$ROOT"
step() { printf '\n== %s (%s)\n' "$1" "$(date -u +%H:%M:%S)"; }

step "1. venv $VENV"
if ! "$VENV/bin/python" -c "import mjlab, meshmimic_mjlab, torch; assert torch.__version__.startswith('2.13.0')" 2>/dev/null; then
  [ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
  PIN="$WORK/torch-pin.txt"
  echo "torch==2.13.0" > "$PIN"
  "$VENV/bin/pip" install -q torch==2.13.0          # a CPU build where the index has one (here: a local file)
  WHEELS=()
  [ -d "$HOME/.cache/meshmimic/wheels" ] && WHEELS=(--find-links "$HOME/.cache/meshmimic/wheels")
  "$VENV/bin/pip" install -q -c "$PIN" "${WHEELS[@]}" mjlab==1.6.0
  "$VENV/bin/pip" install -q -c "$PIN" -e integrations/mjlab
fi
"$VENV/bin/python" - <<'EOF'
import importlib.metadata as md
print({p: md.version(p) for p in ("mjlab", "mujoco", "mujoco-warp", "torch", "meshmimic-mjlab")})
EOF

step "2. export CB2"
"$PY" -m meshmimic_envs.cli export mjlab --scene CB2 --out "$WORK/CB2-mjlab" --overwrite
export MESHMIMIC_MJLAB_SCENE="$WORK/CB2-mjlab"

step "3. mjlab train (CPU, $ENVS envs, $ITERS iterations)"
rm -rf "$WORK/logs"
(cd "$WORK" && "$VENV/bin/train" Mjlab-MeshMimic-Tracking-G1 --gpu-ids None \
  --env.scene.num-envs "$ENVS" --agent.max-iterations "$ITERS" --agent.save-interval 1000 \
  --agent.logger tensorboard --log-root "$WORK/logs") > "$WORK/train.log" 2>&1 \
  || { tail -40 "$WORK/train.log"; exit 1; }
grep -E "Learning iteration|Steps per second|Mean reward" "$WORK/train.log" | sed 's/\x1b\[[0-9;]*m//g'
CKPT=$(ls -t "$WORK"/logs/meshmimic_g1_tracking/*/model_*.pt | head -1)
echo "checkpoint: $CKPT"

step "4. play + export (headless, mjlab's runner and ONNX exporter)"
"$VENV/bin/python" -m meshmimic_mjlab.play --checkpoint "$CKPT" --out-dir "$WORK/export" \
  --episodes 2 --json "$WORK/play.json" > "$WORK/play.log" 2>&1 || { tail -40 "$WORK/play.log"; exit 1; }
cat "$WORK/play.json"

step "5. bundle + meshmimic deploy --backend sim2sim"
"$PY" -m meshmimic_envs.deploy.mjlab_policy "$WORK/export/export.onnx" --out "$WORK/bundle" \
  --clip-id CB2 --pairs "$WORK/export/pairs.npz" | tee "$WORK/bundle.json"
# lockstep sim2sim on CB2's terrain; the stale-state watchdog relaxed for a loaded machine; a DDS
# domain of its own (DOMAIN, 17) so that a test suite's sim2sim on domain 1 cannot talk to it
"$PY" -m meshmimic_envs.cli deploy --bundle "$WORK/bundle" --backend sim2sim --scene CB2 \
  --duration 3 --sync lockstep --stale-timeout 1.0 --domain "${DOMAIN:-17}" --summary "$WORK/deploy.json" \
  > /dev/null 2> "$WORK/deploy.log" || { tail -20 "$WORK/deploy.log"; exit 1; }
"$PY" - "$WORK" <<'EOF'
import json, sys
d = json.load(open(f"{sys.argv[1]}/deploy.json"))
print({k: d[k] for k in ("final_state", "time_up_s", "falls", "policy_steps", "ticks")},
      "safety events:", [e["kind"] for e in d["safety_events"]])
sys.exit(0 if d["policy_steps"] > 0 else 1)  # the policy ran (an untrained one falls: expected)
EOF

step "6. contact heights: mjlab scene vs MeshMimic-CB2-v0 (contacts within 1 cm of the terrain)"
"$VENV/bin/python" -m meshmimic_mjlab.replay --margin 0.01 --out "$WORK/contacts_mjlab.json" > "$WORK/replay.log" 2>&1 \
  || { tail -30 "$WORK/replay.log"; exit 1; }
tail -1 "$WORK/replay.log"
"$PY" - "$WORK" <<'EOF'
import json, sys
from meshmimic_envs.export.mjlab import compare_contact_heights, reference_contact_heights
work = sys.argv[1]
ours = reference_contact_heights("CB2", margin=0.01)
json.dump(ours, open(f"{work}/contacts_meshmimic.json", "w"))
theirs = json.load(open(f"{work}/contacts_mjlab.json"))
r = compare_contact_heights(ours, theirs, tol=1e-3)
json.dump(r, open(f"{work}/contacts_compare.json", "w"), indent=2)
print(json.dumps(r, indent=2))
sys.exit(0 if r["ok"] else 1)
EOF

step "7. samples/s on this machine: mjlab ($ENVS CPU envs) beside meshmimic train"
rm -rf "$WORK/ours"
"$PY" -m meshmimic_envs.cli train --scene CB2 --timesteps "$OURS_STEPS" --out "$WORK/ours" \
  --eval-episodes 0 --no-video --no-tensorboard > "$WORK/ours.log" 2>&1 || { tail -20 "$WORK/ours.log"; exit 1; }
"$PY" - "$WORK" "$ENVS" <<'EOF'
import json, re, statistics, sys
work, envs = sys.argv[1], int(sys.argv[2])
text = open(f"{work}/train.log").read()
sps = [float(x) for x in re.findall(r"Steps per second:\s*([0-9.]+)", text)]
later = sps[1:] or sps  # the first iteration includes warm-up
ours = json.load(open(f"{work}/ours/config.json"))
result = {
    "mjlab_train_steps_per_s_per_iteration": sps,
    "mjlab_train_steps_per_s_median_after_first": statistics.median(later),
    "mjlab_envs": envs,
    "meshmimic_train_steps_per_s": round(ours["steps_per_s"], 1),
    "meshmimic_num_envs": ours.get("train", {}).get("num_envs"),
    "meshmimic_timesteps": ours["num_timesteps"],
}
json.dump(result, open(f"{work}/throughput.json", "w"), indent=2)
print(json.dumps(result, indent=2))
EOF
step "all checks passed ($WORK)"
