"""``meshmimic reconstruct DIR --out OUT``: metric motion and terrain from a capture bundle."""

from __future__ import annotations

import json
from pathlib import Path

from meshmimic_envs.atomic import atomic_path, write_text_atomic


def _write_json(path: Path, data: dict) -> None:
    write_text_atomic(path, json.dumps(data, indent=1, default=float))


def _reconstruct(args) -> int:
    import dataclasses

    from meshmimic_envs.capture import CaptureBundle
    from meshmimic_envs.errors import InvalidConfig
    from meshmimic_envs.reconstruct import ReconstructCfg, reconstruct

    try:
        overrides = json.loads(args.cfg) if args.cfg else {}
    except ValueError as exc:
        raise InvalidConfig(f"--cfg is not valid JSON: {exc}") from None
    fields = {f.name for f in dataclasses.fields(ReconstructCfg)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise InvalidConfig(
            f"--cfg: unknown ReconstructCfg fields {unknown}; valid: {sorted(fields)}"
        )
    cfg = ReconstructCfg(**overrides)
    bundle = CaptureBundle.load(args.bundle)
    from meshmimic_envs.progress import progress_default

    motion, terrain, report = reconstruct(bundle, cfg, mode=args.mode, progress=progress_default())
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    motion.save(out / "motion.npz")
    mesh = terrain.mesh() if (terrain.boxes or terrain.meshes) else None
    with atomic_path(out / "terrain.obj") as tmp:
        if mesh is not None and len(mesh.faces):
            mesh.export(tmp, file_type="obj")
        else:  # no solids: an empty OBJ (the ground z = 0 is implied)
            tmp.write_text("# no solids; ground plane z = 0\n")
    terrain.save(out / "terrain")
    report["config"] = cfg.to_dict()
    report["bundle"] = str(args.bundle)
    _write_json(out / "report.json", report)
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
