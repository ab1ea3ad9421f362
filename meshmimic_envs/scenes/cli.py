"""``meshmimic build-scene <Scene>`` and ``meshmimic build-scene --motion F --terrain F --name
X``."""

from __future__ import annotations

import json

from meshmimic_envs.argtypes import check_name, out_path
from meshmimic_envs.errors import InvalidConfig, NameNotFound
from meshmimic_envs.human.files import load_motion_file
from meshmimic_envs.scenes.scene import CANONICAL_SCENES, DATASETS_ENV, datasets_root


def _build(args) -> int:
    from meshmimic_envs.scenes.build import build_scene, recipe_from_files
    from meshmimic_envs.scenes.recipes import SCENES

    if args.name is not None and not args.motion:
        raise InvalidConfig("build-scene --name goes with --motion FILE (your own scene)")
    if args.terrain is not None and not args.motion:
        raise InvalidConfig("build-scene --terrain goes with --motion FILE (your own scene)")
    if args.motion:
        if not args.name:
            raise InvalidConfig(
                "build-scene --motion needs --name X (the env becomes MeshMimic-X-v0)"
            )
        check_name(args.name, "build-scene --name")
        if args.name in CANONICAL_SCENES:
            raise InvalidConfig(
                f"build-scene --name {args.name!r} is a canonical scene's name; choose another "
                f"(canonical: {', '.join(CANONICAL_SCENES)})"
            )
        if args.scenes or args.all:
            raise InvalidConfig("build-scene: give scene names, --all, or --motion, not several")
        _check_inputs(args.motion, args.terrain)
        targets = [recipe_from_files(motion=args.motion, terrain=args.terrain, name=args.name)]
    elif args.all:
        targets = list(SCENES)
    elif args.scenes:
        unknown = [n for n in args.scenes if n not in SCENES]
        if unknown:
            raise NameNotFound("scene", unknown[0], list(SCENES), "build-scene")
        targets = args.scenes
    else:
        raise InvalidConfig(
            f"build-scene: name a scene ({', '.join(SCENES)}), --all, or --motion FILE --name X"
        )
    for target in targets:
        folder = build_scene(target, out_root=args.out)
        card = json.loads((folder / "scene.json").read_text())
        print(
            json.dumps(
                {"scene": card["name"], "folder": str(folder), "metrics": card["metrics"]}, indent=2
            )
        )
    _say_how_to_register(args.out)
    return 0


def _check_inputs(motion: str, terrain: str | None) -> None:
    """Read the user's motion and terrain before any work (a bad file fails at once, with its one
    line, not after the retargeting)."""
    from meshmimic_envs.terrain import Terrain

    load_motion_file(motion)
    if terrain is not None:
        Terrain.from_mesh_files([terrain])


def _say_how_to_register(out) -> None:
    """A scene built outside the datasets folder is found by name only with $MESHMIMIC_DATASETS."""
    import sys
    from pathlib import Path

    if out is None or Path(out).resolve() == datasets_root().resolve():
        return
    root = Path(out).resolve()
    print(
        f"meshmimic build-scene: the scene is in {root}, outside the datasets folder "
        f"({datasets_root()}): set {DATASETS_ENV}={root} for gymnasium.make('MeshMimic-<name>-v0') "
        f"and the other commands to find it by name",
        file=sys.stderr,
    )


def register(sub) -> None:
    p = sub.add_parser(
        "build-scene", help="build scenes (motion -> terrain -> retarget -> clip) into datasets/"
    )
    p.add_argument("scenes", nargs="*", help="scene names (Walk1 JB1 JB2 CB1 CB2 SV1 SV2 JCD1)")
    p.add_argument("--all", action="store_true", help="build all eight scenes")
    p.add_argument(
        "--motion", help="your own motion: .bvh, 53-joint mocap .npy, or HumanMotion .npz"
    )
    p.add_argument("--terrain", help="your own terrain mesh (.obj/.stl/.ply); default flat ground")
    p.add_argument("--name", help="scene name for --motion (env id MeshMimic-<name>-v0)")
    p.add_argument(
        "--out",
        default=None,
        type=out_path(file=False),
        help="datasets folder (default: $MESHMIMIC_DATASETS or datasets/)",
    )
    p.set_defaults(func=_build)
