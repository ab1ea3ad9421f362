#!/usr/bin/env bash
# Check that meshmimic-envs[train] and LeRobot install together in ONE fresh venv, and that the official
# LeRobotDataset opens our exports in that venv (issue 19, item 7).
#
#   bash scripts/check_coinstall_lerobot.sh                      # lerobot 0.4.4 + torch 2.10 (Python 3.11)
#   LEROBOT_SPEC="lerobot==0.6.1" TORCH_SPEC="torch==2.11.0" PYTHON=python3.12 bash scripts/check_coinstall_lerobot.sh
#   COINSTALL_VENV=/tmp/co KEEP_VENV=1 bash scripts/check_coinstall_lerobot.sh   # keep the venv afterwards
#
# What it does:
# 1. copies the working tree's files (tracked and untracked, not ignored) into a temp folder, so that the
#    build does not write build/ or *.egg-info into the repository;
# 2. makes a venv WITHOUT the system site-packages and runs one `pip install` of
#    "<copy>[train,lerobot,dev]", "${LEROBOT_SPEC}" and "${TORCH_SPEC}" together: the resolver has to satisfy our torch range and
#    LeRobot's (0.4.4 needs torch<2.11) at once. Torch is pinned in the same command because installing
#    LeRobot alone can swap a CPU torch for a CUDA one. The CPU wheel index (TORCH_CPU_INDEX) is used when
#    it answers; otherwise PyPI's torch is installed (on Linux the CUDA build: it runs on the CPU, no GPU
#    needed, but it is about 4 GB with the nvidia-* wheels), and the script says so;
# 3. `pip check`, then runs tests/test_export_official_loader.py with that venv's python from outside the
#    repository (so `meshmimic_envs` is the installed copy), offline (HF_HUB_OFFLINE=1, empty HF_HOME).
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="${PYTHON:-python3.11}"
LEROBOT_SPEC="${LEROBOT_SPEC:-lerobot==0.4.4}"
TORCH_SPEC="${TORCH_SPEC:-torch==2.10.0}"
TORCH_CPU_INDEX="${TORCH_CPU_INDEX:-https://download.pytorch.org/whl/cpu}"
WORK="$(mktemp -d "${TMPDIR:-/tmp}/meshmimic-coinstall.XXXX")"
VENV="${COINSTALL_VENV:-${WORK}/venv}"
cleanup() {
  if [ "${KEEP_VENV:-0}" = "1" ]; then
    rm -rf "${WORK}/src" "${WORK}/hf" "${WORK}/run"
    echo "kept ${VENV}"
  else
    rm -rf "${WORK}"
    [ -n "${COINSTALL_VENV:-}" ] && rm -rf "${COINSTALL_VENV}"
  fi
}
trap cleanup EXIT

echo "== source: the working tree of ${REPO}"
mkdir -p "${WORK}/src"
(cd "${REPO}" && git ls-files -co --exclude-standard -z | xargs -0 tar -cf - --no-recursion) \
  | tar -xf - -C "${WORK}/src"

echo "== fresh venv ${VENV} ($("${PY}" --version))"
[ -e "${VENV}" ] && { echo "refusing to reuse ${VENV}: give a new COINSTALL_VENV" >&2; exit 2; }
"${PY}" -m venv "${VENV}"
PIP=("${VENV}/bin/pip" --disable-pip-version-check)

INDEX_ARGS=()
# a plain HTTP request: `pip index` would also answer from the configured extra indexes
if "${VENV}/bin/python" -c "import sys, urllib.request; urllib.request.urlopen(sys.argv[1] + '/torch/', timeout=20)" \
  "${TORCH_CPU_INDEX}" >/dev/null 2>&1; then
  INDEX_ARGS=(--extra-index-url "${TORCH_CPU_INDEX}")
  echo "== torch: ${TORCH_SPEC} from the CPU index ${TORCH_CPU_INDEX}"
else
  echo "== torch: ${TORCH_CPU_INDEX} does not answer here; ${TORCH_SPEC} from PyPI (CUDA build, runs on the CPU)"
fi

echo "== one pip install: meshmimic-envs[train,lerobot,dev] + ${LEROBOT_SPEC} + ${TORCH_SPEC}"
start=$(date +%s)
"${PIP[@]}" install --quiet "${INDEX_ARGS[@]}" "${WORK}/src[train,lerobot,dev]" "${LEROBOT_SPEC}" "${TORCH_SPEC}"
echo "   resolved and installed in $(( $(date +%s) - start )) s"
"${PIP[@]}" check
"${PIP[@]}" list 2>/dev/null | grep -iE "^(meshmimic-envs|lerobot|torch|torchvision|stable.baselines3|numpy|pillow|gymnasium|mujoco) " || true

echo "== the official LeRobotDataset on our exports, in that venv"
mkdir -p "${WORK}/run" "${WORK}/hf"
cd "${WORK}/run"  # not the repository: `import meshmimic_envs` must find the installed copy
"${VENV}/bin/python" - <<'EOF'
import meshmimic_envs, lerobot, torch
from pathlib import Path
assert "site-packages" in meshmimic_envs.__file__, meshmimic_envs.__file__
print(f"   meshmimic_envs {Path(meshmimic_envs.__file__).parent}")
print(f"   lerobot {lerobot.__version__ if hasattr(lerobot, '__version__') else '?'}, torch {torch.__version__}")
EOF
export HF_HUB_OFFLINE=1 HF_DATASETS_OFFLINE=1 HF_HOME="${WORK}/hf" OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
"${VENV}/bin/python" -m pytest -q -rs -p no:cacheprovider --rootdir "${WORK}/src" \
  "${WORK}/src/tests/test_export_official_loader.py" "$@"
echo "== OK: meshmimic-envs[train] and ${LEROBOT_SPEC} co-install; the official loader opens our exports"
