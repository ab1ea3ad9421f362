"""Our interaction-mesh retargeter vs holosoma-retargeting 0.1.0 (OmniRetarget's), side by side.

    python benchmarks/retarget_vs_holosoma.py --seq 1 --frames 0:150 [--venv DIR] [--work DIR]
        [--out results.json]

1. Installs ``holosoma-retargeting==0.1.0`` in its own venv (default
   ``~/.cache/meshmimic/holosoma-venv``): ``torch==2.13.0`` first (or reuse this interpreter's
   torch 2.13.0 through ``--system-site-packages``), then the package (from PyPI, or the wheel
   under ``~/.cache/meshmimic/wheels`` / ``/tmp/wh``) with ``mujoco==3.3.7`` pinned (under
   mujoco 4 it silently outputs zero joint angles, see PEERS.md).
2. Runs its climbing example on climbing sequence ``--seq`` restricted to output frames ``A:B``
   (30 Hz, every 4th mocap frame; it has no frame-range option, so it gets a truncated copy of the
   ``.npy``), single-threaded, and times the whole process (wall, its frame loop from its progress
   bar, and its CPU time from ``os.wait4``); its log goes to ``WORK/.../holosoma.log``. With
   ``--work`` a finished run is kept and reused.
3. Runs ours on the same frames, twice: on holosoma's own problem (human and boxes scaled by
   1.32/1.78 about the origin, :meth:`Terrain.scaled`, as holosoma does) and on the real, unscaled
   terrain (our default: height-ratio scaling about the supporting foot).
4. Evaluates every output with :func:`meshmimic_envs.retarget.retarget_metrics` on the terrain it
   was solved for, against the human contacts of the human scaled the same way, and prints
   metrics and ratios.
5. Replays every output in its own robot model (holosoma's: the ``*_scaled_*.xml`` scene it
   wrote, its spherehand G1 and scaled boxes; ours: the env model of the terrain) for the
   robot-side stance measure (``retarget.metrics.stance_metrics``: stance feet within 5 mm, their
   speed, the deepest penetration of any collision geom).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HOLOSOMA = "holosoma-retargeting==0.1.0"
HOLOSOMA_HUMAN_HEIGHT = 1.78  # its default_human_height for the mocap climbing data
ROBOT_HEIGHT = 1.32  # its G1 robot_height


def _run(cmd: list[str], **kw) -> None:
    print("+", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, **kw)


def ensure_venv(venv: Path) -> Path:
    """The venv's python, installing holosoma there first if needed."""
    py = venv / "bin" / "python"
    probe = "import holosoma_retargeting, mujoco, torch; assert mujoco.__version__ == '3.3.7'"
    if py.exists() and subprocess.run([str(py), "-c", probe], capture_output=True).returncode == 0:
        return py
    try:
        import torch

        reuse = torch.__version__.split("+")[0] == "2.13.0"
    except ImportError:
        reuse = False
    _run([sys.executable, "-m", "venv", *(["--system-site-packages"] if reuse else []), str(venv)])
    pip = [str(py), "-m", "pip", "install", "-q"]
    if not reuse:
        _run(pip + ["torch==2.13.0"])
    links = [p for p in (Path.home() / ".cache/meshmimic/wheels", Path("/tmp/wh")) if p.is_dir()]
    _run(pip + [f"--find-links={p}" for p in links] + [HOLOSOMA, "mujoco==3.3.7", "numpy==2.3.5"])
    return py


def run_holosoma(
    py: Path, seq: int, frames: tuple[int, int], work: Path
) -> tuple[np.ndarray, float, float | None, object]:
    """Holosoma's climbing retargeter on output frames ``frames``; returns (qpos (T, 36), wall
    seconds, seconds of its frame loop or None, its MuJoCo model of the problem).

    A finished run in ``work`` (its output and ``timing.json``) is reused, not run again."""
    task = f"mocap_climb_seq_{seq}"
    root = work / "holosoma_retargeting"
    out = work / "out"
    timing = work / "timing.json"
    if timing.exists() and list(out.rglob(f"{task}_original.npz")):
        print(f"reusing holosoma's finished run in {work}", flush=True)
        return _holosoma_result(root, out, task, json.loads(timing.read_text()))
    pkg = Path(
        subprocess.run(
            [
                str(py),
                "-c",
                "import holosoma_retargeting, os; "
                "print(os.path.dirname(holosoma_retargeting.__file__))",
            ],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    )
    if root.exists():
        shutil.rmtree(root)
    shutil.copytree(pkg, root, ignore=shutil.ignore_patterns("models", "__pycache__"))
    (root / "models").symlink_to(pkg / "models")
    (npy,) = sorted((root / "demo_data" / "climb" / task).glob("*.npy"))
    full = np.load(npy)
    a, b = frames
    np.save(npy, full[4 * a : 4 * b])  # it keeps every 4th frame (120 -> 30 Hz)
    cmd = [
        str(py),
        "examples/robot_retarget.py",
        "--data_path",
        "demo_data/climb",
        "--task-type",
        "climbing",
        "--task-name",
        task,
        "--data_format",
        "mocap",
        "--robot-config.robot-urdf-file",
        "models/g1/g1_29dof_spherehand.urdf",
        "--save_dir",
        str(out),
    ]
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    start = time.perf_counter()
    print("+", " ".join(cmd), f"> {work / 'holosoma.log'}", flush=True)
    with open(work / "holosoma.log", "w") as log_file:
        proc = subprocess.Popen(cmd, cwd=root, env=env, stdout=log_file, stderr=subprocess.STDOUT)
        _, status, usage = os.wait4(proc.pid, 0)  # its CPU time: the machine is shared
    wall = time.perf_counter() - start
    cpu = usage.ru_utime + usage.ru_stime
    log = (work / "holosoma.log").read_text(errors="replace")
    code = os.waitstatus_to_exitcode(status)
    if code != 0:
        print(log[-4000:])
        raise RuntimeError(f"holosoma exited with {code}")
    # its tqdm bar over frames: the last "N/N [MM:SS" gives the loop time without start-up
    done = re.findall(r"(\d+)/\1 \[(?:(\d+):)?(\d+):(\d+)", log)
    loop = None
    if done:
        _, h, m, sec = done[-1]
        loop = 3600 * int(h or 0) + 60 * int(m) + int(sec)
    times = {"wall_s": wall, "loop_s": loop, "cpu_s": cpu, "seq": seq, "frames": list(frames)}
    timing.write_text(json.dumps(times))
    return _holosoma_result(root, out, task, times)


def _holosoma_result(root: Path, out: Path, task: str, times: dict):
    (res,) = sorted(out.rglob(f"{task}_original.npz"))
    model = holosoma_model(root / "demo_data" / "climb" / task)
    with np.load(res) as z:
        qpos = np.asarray(z["qpos"], dtype=float)
    return qpos, times["wall_s"], times["loop_s"], times.get("cpu_s"), model


def holosoma_model(task_dir: Path):
    """Holosoma's own MuJoCo model of the problem it solved: its G1 (spherehand) with the boxes it
    scaled, the ``*_scaled_*.xml`` scene it writes beside the data (compiled with our mujoco)."""
    import mujoco

    scaled = sorted(task_dir.glob("*_scaled_*.xml"), key=lambda p: p.stat().st_mtime)
    if not scaled:
        raise RuntimeError(f"holosoma wrote no scaled scene model in {task_dir}")
    return mujoco.MjModel.from_xml_path(str(scaled[-1]))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seq", type=int, default=0)
    parser.add_argument("--frames", default="0:150", help="output frames A:B at 30 Hz")
    parser.add_argument("--venv", default=str(Path.home() / ".cache/meshmimic/holosoma-venv"))
    parser.add_argument("--out", default=None, help="write all figures as JSON here")
    parser.add_argument(
        "--work",
        default=None,
        help="keep holosoma's run under WORK/holosoma_seqN_A_B and reuse it when finished "
        "(default: a temporary folder, run every time)",
    )
    args = parser.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    a, b = (int(x) for x in args.frames.split(":"))

    from meshmimic_envs import assets
    from meshmimic_envs.human import load_climb
    from meshmimic_envs.retarget import RetargetCfg, retarget_detailed, retarget_metrics
    from meshmimic_envs.retarget.contacts import human_contact_labels
    from meshmimic_envs.retarget.mapping import human_keypoints, scale_keypoints
    from meshmimic_envs.retarget.retarget import to_solve_rate
    from meshmimic_envs.terrain import Terrain

    motion = load_climb(args.seq)
    terrain = Terrain.from_mesh_files(assets.climb_box_files(args.seq), name=f"climb{args.seq}")
    s = ROBOT_HEIGHT / HOLOSOMA_HUMAN_HEIGHT
    terrain_h = terrain.scaled(s)  # holosoma scales the boxes about the origin too

    py = ensure_venv(Path(args.venv))
    if args.work:
        work = Path(args.work) / f"holosoma_seq{args.seq}_{a}_{b}"
        work.mkdir(parents=True, exist_ok=True)
        q_holo, wall_holo, loop_holo, cpu_holo, model_holo = run_holosoma(
            py, args.seq, (a, b), work
        )
    else:
        with tempfile.TemporaryDirectory(prefix="holosoma-bench-") as tmp:
            q_holo, wall_holo, loop_holo, cpu_holo, model_holo = run_holosoma(
                py, args.seq, (a, b), Path(tmp)
            )
    n = min(len(q_holo), b - a)
    q_holo = q_holo[:n]

    cfg_same = RetargetCfg(human_scale=s, scale_about="origin")
    start, cpu0 = time.perf_counter(), time.process_time()
    ours_same = retarget_detailed(motion, terrain_h, cfg_same, frames=(a, a + n))
    wall_same, cpu_same = time.perf_counter() - start, time.process_time() - cpu0
    start, cpu0 = time.perf_counter(), time.process_time()
    ours_real = retarget_detailed(motion, terrain, RetargetCfg(), frames=(a, a + n))
    wall_real, cpu_real = time.perf_counter() - start, time.process_time() - cpu0

    kp = scale_keypoints(human_keypoints(to_solve_rate(motion, 30.0).slice(a, a + n)), s, "origin")
    contacts_h = human_contact_labels(
        kp, 30.0, terrain_h, cfg_same, sole_offset=ours_same.sole_offset
    )  # the labels ours solved against (same human, same scaled boxes)
    rows = {
        "holosoma (its scaled boxes)": retarget_metrics(
            q_holo, 30.0, terrain_h, contacts_h, seconds_per_frame=wall_holo / n
        ),
        "ours (same scaled boxes)": ours_same.metrics(terrain_h),
        "ours (real terrain)": ours_real.metrics(terrain),
    }
    # what the physics sees, each output in its own robot model (the two G1 models' collision
    # geometry differs: scored in the other's model each penetrates): stance feet within 5 mm
    from meshmimic_envs.retarget.metrics import scene_model, stance_metrics

    own = {
        "holosoma (its scaled boxes)": (q_holo, model_holo),
        "ours (same scaled boxes)": (ours_same.qpos, scene_model(terrain_h)),
        "ours (real terrain)": (ours_real.qpos, scene_model(terrain)),
    }
    for nm, (q, model) in own.items():
        st = stance_metrics(q, 30.0, model)
        rows[nm]["robot_stance"] = st
        rows[nm]["stance_speed_mean_cm_s"] = st["stance_speed_mean_cm_s"]
        rows[nm]["stance_fast_fraction"] = st["stance_fast_fraction"]
        rows[nm]["stance_penetration_max_cm"] = st["penetration_max_cm"]
    rows["ours (same scaled boxes)"]["wall_seconds_per_frame"] = wall_same / n
    rows["ours (real terrain)"]["wall_seconds_per_frame"] = wall_real / n
    rows["holosoma (its scaled boxes)"]["wall_seconds_per_frame"] = wall_holo / n
    # CPU seconds of the whole run (start-up included) per frame: what a shared machine's load
    # does not inflate as much as wall time
    rows["ours (same scaled boxes)"]["cpu_seconds_per_frame"] = cpu_same / n
    rows["ours (real terrain)"]["cpu_seconds_per_frame"] = cpu_real / n
    rows["holosoma (its scaled boxes)"]["cpu_seconds_per_frame"] = (
        None if cpu_holo is None else cpu_holo / n
    )
    if loop_holo is not None:  # its frame loop only, without start-up (model loading, first setup)
        rows["holosoma (its scaled boxes)"]["seconds_per_frame"] = loop_holo / n

    keys = [
        "seconds_per_frame",
        "wall_seconds_per_frame",
        "cpu_seconds_per_frame",
        "penetration_max_m",
        "penetration_mean_m",
        "penetration_frames_over_1cm",
        "foot_sliding_fraction",
        "foot_sliding_mean_speed_mps",
        "contact_preservation",
        "contact_preservation_feet",
        "contact_preservation_hands",
        "joint_limit_violation_frames",
        "velocity_limit_violation_frames",
        "human_contacts",
        "stance_speed_mean_cm_s",
        "stance_fast_fraction",
        "stance_penetration_max_cm",
    ]
    names = list(rows)
    print(
        f"\nclimbing sequence {args.seq}, output frames {a}:{a + n} at 30 Hz ({n} frames), one core"
    )
    print(
        f"{'metric':34s}"
        + "".join(f"{nm:>30s}" for nm in names)
        + f"{'holosoma / ours(same)':>24s}"
    )
    for k in keys:
        vals = [rows[nm].get(k) for nm in names]
        ho, us = vals[0], vals[1]
        ratio = f"{ho / us:.2f}" if isinstance(us, float) and us > 1e-12 else "-"
        cells = "".join(f"{'-':>30s}" if v is None else f"{v:>30.4g}" for v in vals)
        print(f"{k:34s}" + cells + f"{ratio:>24s}")
    speedup = rows[names[0]]["seconds_per_frame"] / rows[names[1]]["seconds_per_frame"]
    wall_speedup = (
        rows[names[0]]["wall_seconds_per_frame"] / rows[names[1]]["wall_seconds_per_frame"]
    )
    cpu_h, cpu_o = (rows[nm]["cpu_seconds_per_frame"] for nm in names[:2])
    cpu_speedup = None if cpu_h is None else cpu_h / cpu_o
    print(
        f"\nspeed: ours is {speedup:.1f}x faster per frame than holosoma (frame loops: our solve,"
        f" its tqdm loop without start-up); {wall_speedup:.1f}x in wall time of the whole runs"
        + ("" if cpu_speedup is None else f"; {cpu_speedup:.1f}x in CPU time of the whole runs")
    )
    if args.out:
        Path(args.out).write_text(
            json.dumps(
                {
                    "seq": args.seq,
                    "frames": [a, a + n],
                    "rows": rows,
                    "speedup": speedup,
                    "wall_speedup": wall_speedup,
                    "cpu_speedup": cpu_speedup,
                },
                indent=2,
            )
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
