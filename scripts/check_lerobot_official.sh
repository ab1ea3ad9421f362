#!/usr/bin/env bash
# Prove that the official LeRobot loader opens the datasets we write, offline.
#
# Creates its own venv (once), installs a LeRobot release in it and runs
# tests/test_export_official_loader.py there with HF_HUB_OFFLINE=1.
#
#   bash scripts/check_lerobot_official.sh                 # lerobot-dataset 0.4.4 (import ledataset)
#   LEROBOT_SPEC="lerobot==0.4.4" bash scripts/check_lerobot_official.sh
#   LEROBOT_VIDEO=1 bash scripts/check_lerobot_official.sh   # also decode our mp4s (torchcodec)
#
# The venv sees the system site-packages (numpy, pyarrow, mujoco, gymnasium), so only LeRobot and its own
# dependencies go into it. lerobot-dataset imports torchvision at module import, and PyPI's torchvision is
# linked against the CUDA torch (libc10_cuda.so), so it does not load beside the CPU torch 2.13 of this
# machine: the venv gets the matching pair torch 2.14.1 + torchvision 0.29.1 (CUDA builds, about 5.5 GB
# with the nvidia-* wheels; no GPU is needed, they run on the CPU). Both are pinned first so that the
# resolver does not pick other releases. Newer LeRobot releases need Python >= 3.12.
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${LEROBOT_VENV:-${HOME}/.cache/meshmimic/lerobot-venv}"
SPEC="${LEROBOT_SPEC:-lerobot-dataset==0.4.4}"
PY="${PYTHON:-python3}"

has_loader() {
  "${VENV}/bin/python" -c "import ledataset.datasets.lerobot_dataset" 2>/dev/null \
    || "${VENV}/bin/python" -c "import lerobot.datasets.lerobot_dataset" 2>/dev/null
}
if [ ! -x "${VENV}/bin/python" ] || ! has_loader; then
  echo "creating ${VENV} with ${SPEC}"
  "${PY}" -m venv --system-site-packages "${VENV}"
  "${VENV}/bin/pip" install --quiet "torch==2.14.1" "torchvision==0.29.1"
  "${VENV}/bin/pip" install --quiet "${SPEC}"
fi
# Optional: video decoding in the official loader needs torchcodec and FFmpeg's shared libraries
# (Debian 12: FFmpeg 5.1). Opt in, since it installs system packages.
if [ "${LEROBOT_VIDEO:-0}" = "1" ] && ! "${VENV}/bin/python" -c "import torchcodec.decoders" 2>/dev/null; then
  if command -v apt-get >/dev/null; then
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q libavcodec59 libavformat59 libavutil57 \
      libswscale6 libswresample4 libavdevice59 libavfilter8 >/dev/null
  fi
  "${VENV}/bin/pip" install --quiet "torchcodec==1.0.0"
fi
"${VENV}/bin/pip" show lerobot-dataset lerobot 2>/dev/null | grep -E "^(Name|Version)" || true

cd "${REPO}"
export HF_HUB_OFFLINE=1 HF_DATASETS_OFFLINE=1 OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
# HF_HOME points to an empty folder so that nothing cached from the hub can make the test pass.
HF_HOME="$(mktemp -d)"
export HF_HOME
trap 'rm -rf "${HF_HOME}"' EXIT
"${VENV}/bin/python" -m pytest tests/test_export_official_loader.py -q -rs -p no:cacheprovider "$@"
