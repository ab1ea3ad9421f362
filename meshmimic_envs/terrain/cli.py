"""``meshmimic terrain fit|info``: fit primitives to a point cloud; describe a terrain file."""

from __future__ import annotations

import json
from dataclasses import asdict, fields
from pathlib import Path

from meshmimic_envs.argtypes import SEED, name, number, out_path
from meshmimic_envs.atomic import atomic_dir, write_text_atomic
from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.terrain.fit import FitCfg, fit_terrain
from meshmimic_envs.terrain.readers import POINT_FORMATS, load_points_file
from meshmimic_envs.terrain.terrain import Terrain


def _fit(args) -> int:

    points = load_points_file(args.points)
    overrides = {
        f.name: getattr(args, f.name)
        for f in fields(FitCfg)
        if getattr(args, f.name, None) is not None
    }
    overrides.setdefault("name", Path(args.points).stem)
    cfg = FitCfg(**overrides)
    out = Path(args.out)
    if out.is_dir() and any(out.iterdir()) and not (out / "primitives.json").is_file():
        # the terrain replaces --out as a whole: never a folder that is not a terrain folder
        raise InvalidConfig(f"--out {out}: exists and is not a terrain folder; give a new folder")
    terrain = fit_terrain(points, cfg=cfg)
    resolved = {
        "command": "meshmimic terrain fit",
        "points": str(Path(args.points).resolve()),
        "out": str(out.resolve()),
        "cfg": asdict(cfg),
    }
    with atomic_dir(out) as tmp:  # terrain.obj, primitives.json and fit_config.json appear together
        terrain.save(tmp)
        write_text_atomic(tmp / "fit_config.json", json.dumps(resolved, indent=1))
    summary = terrain.summary()
    summary.pop("metadata")
    print(json.dumps({"out": str(out), **summary}, indent=1))
    return 0


def _info(args) -> int:

    path = Path(args.file)
    if path.suffix.lower() in POINT_FORMATS and path.suffix.lower() != ".ply":
        pts = load_points_file(path)
        print(
            json.dumps(
                {
                    "file": str(path),
                    "points": len(pts),
                    "bounds": [pts.min(0).tolist(), pts.max(0).tolist()],
                },
                indent=1,
            )
        )
        return 0
    print(json.dumps({"file": str(path), **Terrain.load(path).summary()}, indent=1))
    return 0


def register(sub) -> None:
    p = sub.add_parser(
        "terrain", help="fit terrain primitives to point clouds; inspect terrain files"
    )
    s = p.add_subparsers(dest="terrain_command", metavar="ACTION", required=True)
    f = s.add_parser(
        "fit", help="fit planar primitives (boxes, ramps) to POINTS.{npy,ply,xyz} (m, z up)"
    )
    f.add_argument("points", help="point cloud: .npy (N, 3), .ply, or .xyz/.txt/.csv columns x y z")
    f.add_argument(
        "--out",
        required=True,
        type=out_path(file=False),
        help="folder to write terrain.obj and primitives.json into",
    )
    f.add_argument(
        "--name", type=name("terrain name"), help="terrain name (default: the file stem)"
    )
    f.add_argument(
        "--noise",
        type=number(float, low=0.0, low_open=True, high=1.0),
        help="expected noise std of the points, m, in (0, 1] (default 0.02)",
    )
    f.add_argument(
        "--min-plane-points",
        dest="min_plane_points",
        type=number(int, low=3),
        help="smallest planar region kept, points, >= 3 (default 80)",
    )
    f.add_argument("--seed", type=SEED, help="RANSAC seed, 0 <= seed < 2**32 (default 0)")
    f.set_defaults(func=_fit)
    i = s.add_parser(
        "info", help="describe a terrain (folder, primitives.json, OBJ/STL/PLY) or a cloud"
    )
    i.add_argument("file")
    i.set_defaults(func=_info)
