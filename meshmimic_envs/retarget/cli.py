"""``meshmimic retarget``: retarget a human motion onto the G1 on a terrain; prints the metrics as
JSON.

    meshmimic retarget --motion FILE --terrain FILE [FILE ...] --out clip.npz [--frames A:B] [--fps
    30]

``--motion``: a BVH, a 53-joint mocap ``.npy`` (120 Hz) or a HumanMotion ``.npz`` (the formats of
``build-scene --motion``); ``--terrain``: a terrain
folder / ``primitives.json`` (``Terrain.save``) or one or more mesh files (the climbing sequences'
box OBJs). Writes the clip, ``<name>.metrics.json`` and the resolved configuration
``<name>.config.json`` beside it.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from meshmimic_envs.argtypes import nonneg_int, number
from meshmimic_envs.atomic import write_json_atomic
from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.human.files import load_motion_file
from meshmimic_envs.progress import add_progress_flag
from meshmimic_envs.progress import resolve as resolve_progress
from meshmimic_envs.retarget import RetargetCfg
from meshmimic_envs.retarget.augment import retarget_augmented
from meshmimic_envs.retarget.retarget import retarget_detailed


def _write_json(path: Path, data: dict) -> None:
    write_json_atomic(path, data)


def parse_frames(text: str | None) -> tuple[int, int | None] | None:
    """``"A:B"`` -> (A, B); ``"A:"`` -> (A, None); None -> None."""
    if not text:
        return None
    try:
        a, b = text.split(":")
        start, stop = int(a or 0), (int(b) if b else None)
    except ValueError:
        raise InvalidConfig(
            f"--frames must look like A:B (frames at the solve rate), got {text!r}"
        ) from None
    if start < 0 or (stop is not None and stop <= start):
        raise InvalidConfig(f"--frames A:B needs 0 <= A < B, got {text!r}")
    return start, stop


def load_motion(path: str):
    """Every format ``build-scene --motion`` reads: ``.bvh``, 53-joint mocap ``.npy``,
    HumanMotion ``.npz`` (:func:`~meshmimic_envs.human.files.load_motion_file`)."""

    return load_motion_file(path)


def load_terrain(paths: list[str]):
    from meshmimic_envs.terrain import Terrain

    if len(paths) == 1:
        return Terrain.load(paths[0])
    return Terrain.from_mesh_files(paths, name=Path(paths[0]).parent.parent.name or "terrain")


def _check_solver(name: str) -> None:
    import qpsolvers

    valid = sorted({"clarabel", *qpsolvers.available_solvers})
    if name not in valid:
        from meshmimic_envs.errors import NameNotFound

        raise NameNotFound("QP solver", name, valid, "--solver (installed)")


def _run(args) -> int:

    if (args.augment_box is None) != (args.augment_height is None):
        raise InvalidConfig("--augment-box and --augment-height go together; give both or neither")
    _check_solver(args.solver)
    cfg = RetargetCfg(
        solve_fps=args.fps,
        clip_fps=args.clip_fps,
        solver=args.solver,
        progress=resolve_progress(args.progress),
        sole_offset=args.sole_offset,
        base_accel_limit=args.base_accel_limit or None,
    )
    motion = load_motion(args.motion)
    terrain = load_terrain(args.terrain)
    frames = parse_frames(args.frames)
    if args.augment_box is not None:
        result, terrain = retarget_augmented(
            motion,
            terrain,
            cfg,
            box_index=args.augment_box,
            height=args.augment_height,
            frames=frames,
        )
    else:
        result = retarget_detailed(motion, terrain, cfg, frames=frames)
    out = Path(args.out)
    result.clip.save(out)
    metrics = result.metrics(terrain)
    metrics.update(
        scale=result.scale,
        clip_frames=result.clip.num_frames,
        clip_fps=result.clip.fps,
        motion=str(args.motion),
        terrain=[str(p) for p in args.terrain],
    )
    stem = out.with_suffix("")
    _write_json(Path(f"{stem}.metrics.json"), metrics)
    _write_json(
        Path(f"{stem}.config.json"),
        {"command": "retarget", "args": vars(args) | {"func": None}, "cfg": cfg.to_dict()},
    )
    print(json.dumps(metrics, indent=2))
    for name, why in metrics.get("not_measured", {}).items():
        print(f"meshmimic retarget: warning: {name} not measured: {why}", file=sys.stderr)
    for line in metrics.get("warnings", []) + metrics.get("jump_warnings", []):
        print(f"meshmimic retarget: WARNING: {line}", file=sys.stderr)
    return 0


def register(sub) -> None:

    p = sub.add_parser(
        "retarget", help="retarget a human motion onto the G1 on a terrain (interaction mesh + SQP)"
    )
    p.add_argument(
        "--motion",
        required=True,
        help="human motion: .bvh, 53-joint mocap .npy (120 Hz) or HumanMotion .npz",
    )
    p.add_argument(
        "--terrain",
        required=True,
        nargs="+",
        help="terrain folder / primitives.json, or mesh files",
    )
    p.add_argument("--out", required=True, help="output clip .npz")
    p.add_argument(
        "--frames", default=None, help="frame range A:B at the solve rate (default: all)"
    )
    rate = number(float, low=0.0, low_open=True, high=240.0)
    p.add_argument(
        "--fps", type=rate, default=30.0, help="solve rate, Hz, in (0, 240] (default 30)"
    )
    p.add_argument(
        "--clip-fps", type=rate, default=50.0, help="output clip rate, Hz, in (0, 240] (default 50)"
    )
    p.add_argument(
        "--solver",
        default="clarabel",
        help="QP solver (clarabel, or any qpsolvers name, e.g. daqp)",
    )
    p.add_argument(
        "--augment-box",
        type=nonneg_int(),
        default=None,
        help="terrain augmentation: index of the box to resize",
    )
    p.add_argument(
        "--augment-height",
        type=number(float, low=0.0, low_open=True, high=10.0),
        default=None,
        help="new top height of that box, m, in (0, 10]",
    )
    p.add_argument(
        "--sole-offset",
        type=number(float, low=0.0, high=0.3),
        default=None,
        help="height of the human's foot joints above their soles beyond 3 cm, m, in [0, 0.3] "
        "(default: estimated from the motion on each terrain surface)",
    )
    p.add_argument(
        "--base-accel-limit",
        type=number(float, low=0.0, high=1000.0),
        default=50.0,
        help="bound on the pelvis' acceleration between frames, m/s^2, in [0, 1000] (0: off; "
        "default 50: no one-frame jump where a stance hold ends, docs/retarget.md)",
    )
    add_progress_flag(p)
    p.set_defaults(func=_run)
