"""``meshmimic reconstruct DIR --out OUT``: metric motion and terrain from a capture bundle."""

from __future__ import annotations

import json
from pathlib import Path

from meshmimic_envs.atomic import atomic_dir, atomic_path, write_text_atomic
from meshmimic_envs.capture import CaptureBundle
from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.progress import progress_default
from meshmimic_envs.reconstruct import ReconstructCfg, reconstruct


def _write_json(path: Path, data: dict) -> None:
    write_text_atomic(path, json.dumps(data, indent=1, default=float))


def _check_override_types(defaults, overrides: dict) -> None:
    """Each ``--cfg`` value has the kind of its field's default (a finite number for a number, a
    bool for a bool, a string for a string)."""
    import math

    for key, value in overrides.items():
        default = getattr(defaults, key)
        if isinstance(default, bool):
            ok = isinstance(value, bool)
        elif isinstance(default, (int, float)):
            ok = (
                isinstance(value, (int, float))
                and not isinstance(value, bool)
                and math.isfinite(value)
                and (isinstance(value, int) or not isinstance(default, int))
            )
        elif isinstance(default, str):
            ok = isinstance(value, str)
        elif default is None:
            ok = value is None or (
                isinstance(value, (int, float))
                and not isinstance(value, bool)
                and math.isfinite(value)
            )
        else:
            ok = isinstance(value, type(default)) or (
                isinstance(default, tuple) and isinstance(value, list)
            )
        if not ok:
            raise InvalidConfig(
                f"--cfg: ReconstructCfg.{key} = {value!r} has the wrong kind; its default is "
                f"{default!r}"
            )


def _reconstruct(args) -> int:
    import dataclasses

    try:
        overrides = json.loads(args.cfg) if args.cfg else {}
    except ValueError as exc:
        raise InvalidConfig(f"--cfg is not valid JSON: {exc}") from None
    if not isinstance(overrides, dict):
        raise InvalidConfig(
            f"--cfg must be a JSON object of ReconstructCfg fields, got {args.cfg!r}"
        )
    fields = {f.name for f in dataclasses.fields(ReconstructCfg)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise InvalidConfig(
            f"--cfg: unknown ReconstructCfg fields {unknown}; valid: {sorted(fields)}"
        )
    _check_override_types(ReconstructCfg(), overrides)
    cfg = ReconstructCfg(**overrides)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InvalidConfig(f"--out {out}: is a file; give a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / "report.json").is_file():
        # the result replaces --out as a whole: never a folder that is not a reconstruction
        raise InvalidConfig(f"--out {out}: exists and is not a reconstruction; give a new folder")
    bundle = CaptureBundle.load(args.bundle)

    motion, terrain, report = reconstruct(bundle, cfg, mode=args.mode, progress=progress_default())
    report["config"] = cfg.to_dict()
    report["bundle"] = str(args.bundle)
    with atomic_dir(out) as folder:  # motion, terrain and report appear together or not at all
        motion.save(folder / "motion.npz")
        mesh = terrain.mesh() if (terrain.boxes or terrain.meshes) else None
        with atomic_path(folder / "terrain.obj") as tmp:
            if mesh is not None and len(mesh.faces):
                mesh.export(tmp, file_type="obj")
            else:  # no solids: an empty OBJ (the ground z = 0 is implied)
                tmp.write_text("# no solids; ground plane z = 0\n")
        terrain.save(folder / "terrain")
        _write_json(folder / "report.json", report)
    print(
        json.dumps(
            {
                "out": str(out),
                "scale": report["scale"],
                **report.get("metrics", {}),
                "frames_per_s": report["timings"]["frames_per_s"],
            },
            default=float,
        )
    )
    return 0


def register(sub) -> None:
    p = sub.add_parser("reconstruct", help="metric human motion and terrain from a capture bundle")
    p.add_argument("bundle", type=Path, help="capture bundle folder (see docs/capture.md)")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument(
        "--mode",
        default="full",
        choices=("raw", "align", "full"),
        help="raw input, alignment only, or alignment + kinematic optimisation (default)",
    )
    p.add_argument(
        "--cfg", default=None, help="JSON overrides of ReconstructCfg, e.g. '{\"l_s\": 0.5}'"
    )
    p.set_defaults(func=_reconstruct)
