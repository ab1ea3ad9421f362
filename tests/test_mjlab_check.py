"""The mjlab path end to end (scripts/mjlab_check.sh): opt-in, it builds a separate venv and trains.

    MESHMIMIC_MJLAB_CHECK=1 python -m pytest -m slow tests/test_mjlab_check.py

Slow (15-25 minutes on a loaded 2-core machine, most of it MuJoCo Warp's first kernel compilation)
and never in the default suite or CI; docs/training.md ("GPU training with mjlab").
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
@pytest.mark.skipif(
    os.environ.get("MESHMIMIC_MJLAB_CHECK") != "1",
    reason="opt-in: set MESHMIMIC_MJLAB_CHECK=1 (builds .venv-mjlab, trains with mjlab on CPU)",
)
def test_mjlab_check_script(tmp_path):
    env = {**os.environ, "PYTHON": sys.executable}
    proc = subprocess.run(
        ["bash", str(ROOT / "scripts" / "mjlab_check.sh"), str(tmp_path)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=3600,
    )
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    contacts = json.loads((tmp_path / "contacts_compare.json").read_text())
    assert contacts["ok"] and contacts["max_height_diff_m"] <= 1e-3
    bundle = json.loads((tmp_path / "bundle.json").read_text())
    assert bundle["torch_vs_bundle"]["max_abs_diff"] < 1e-4
    deploy = json.loads((tmp_path / "deploy.json").read_text())
    assert deploy["policy_steps"] > 0
    assert json.loads((tmp_path / "throughput.json").read_text())["meshmimic_train_steps_per_s"] > 0
