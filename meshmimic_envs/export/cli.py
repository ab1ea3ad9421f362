"""``meshmimic export rollouts|clip|info``: LeRobot v3.0 datasets of rollouts and clips (no hub).

meshmimic export [rollouts] --scene CB2 --episodes 10 [--policy FILE|reference|zero] --out DIR
                          [--overwrite | --append] [--video] [--seed S] [--max-steps N]
    (without --policy: the scene's committed policy bundle, else the reference replay)
meshmimic export clip (CLIP.npz | --scene CB2 | --all-scenes) --out DIR [--overwrite | --append]
meshmimic export info DIR
meshmimic export mjlab --scene CB2 --out DIR [--overwrite]   (an mjlab scene folder, not LeRobot)
"""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

import meshmimic_envs  # noqa: F401  (registers the MeshMimic ids)
from meshmimic_envs.argtypes import SEED, name, out_path, positive_int
from meshmimic_envs.clips.clip import Clip
from meshmimic_envs.envs.registration import env_id as scene_env_id
from meshmimic_envs.envs.registration import parse_env_id
from meshmimic_envs.errors import InvalidConfig, MeshMimicError, NameNotFound
from meshmimic_envs.export.clip_dataset import export_clip, export_scene_clip, scene_card
from meshmimic_envs.export.lerobot_reader import load_lerobot
from meshmimic_envs.export.lerobot_writer import check_output
from meshmimic_envs.export.rollouts import REFERENCE, export_rollouts, load_policy, scene_policy
from meshmimic_envs.progress import progress_default
from meshmimic_envs.scenes.scene import datasets_root, list_scenes, scene_folder

MAX_EPISODES = 100_000
"""Most episodes one export writes."""


def _mode(args) -> str:
    return "append" if args.append else "overwrite" if args.overwrite else "create"


def _command_line(args) -> str:
    """The command that ran, rebuilt from the parsed options (also right under ``main(argv)``)."""
    words = ["meshmimic", "export", args.export_command]
    if getattr(args, "clip", None) is not None:
        words.append(str(args.clip))
    if getattr(args, "all_scenes", False):
        words.append("--all-scenes")
    for key in ("scene", "env", "episodes", "policy", "seed", "max_steps", "terrain", "out"):
        value = getattr(args, key, None)
        if value is not None:
            words += [f"--{key.replace('_', '-')}", str(value)]
    flags = ("overwrite", "append", "video")
    words += [f"--{flag}" for flag in flags if getattr(args, flag, False)]
    return " ".join(shlex.quote(w) for w in words)


def scene_dir(name: str) -> Path:
    """The folder of a built scene, by name (``datasets/<name>/``) or path
    (``meshmimic_envs.scenes``)."""

    return scene_folder(name)


def _choose_policy(args, env_id: str) -> tuple[str, str | None, str]:
    """``(env_id, policy, what)``: ``--policy`` as given, else the scene's committed policy bundle
    (in the env it was trained for), else the reference replay; ``what`` says which, for the card
    and the terminal."""

    if args.policy not in (None, "auto"):
        if args.policy == REFERENCE:
            return env_id, REFERENCE, "the reference replay (PD targets of the reference motion)"
        if args.policy == "zero":
            return env_id, "zero", "zero action (PD targets at the default pose)"
        return env_id, args.policy, f"policy {args.policy}"

    scene = args.scene
    if scene is None:
        try:
            scene = parse_env_id(env_id).scene
        except InvalidConfig:  # another Gymnasium env: no bundle of ours
            scene = None
    found = scene_policy(scene) if scene else None
    if found is not None and (args.env is None or args.env == found.env_id):
        print(
            f"meshmimic export: rolling out the trained policy {found.bundle} in {found.env_id}",
            file=sys.stderr,
        )
        return found.env_id, str(found.bundle), f"the trained policy bundle {found.bundle.name}"
    print(
        f"meshmimic export: {env_id} has no trained policy (give --policy FILE); recording the "
        "reference replay: the actions are the reference motion's PD targets, not a policy's",
        file=sys.stderr,
    )
    return env_id, REFERENCE, "the reference replay (PD targets of the reference motion)"


def _rollouts(args) -> int:

    # an unknown scene, or how to build it: one clear line before anything else is said or done
    folder = scene_dir(args.scene) if args.scene else None
    check_output(args.out, _mode(args))
    if args.env and ":" not in args.env:
        import gymnasium as gym

        if args.env not in gym.registry:
            choices = sorted(k for k in gym.registry if k.startswith("MeshMimic"))
            raise NameNotFound("env id", args.env, choices, "--env (gymnasium registry)")
    env_id = args.env or scene_env_id(args.scene)
    env_id, policy, what = _choose_policy(args, env_id)
    card, terrain = None, None
    if policy not in ("reference", "zero") and not Path(policy).is_dir():
        policy = _load_policy(Path(policy))  # a file: read before anything is written
    if args.scene:
        if folder is not None:
            card = scene_card(
                folder,
                title=f"MeshMimic {args.scene}: "
                + ("reference replay" if policy == "reference" else "policy rollouts"),
                description=f"{args.episodes} episodes of {env_id}: {what}.",
                command=_command_line(args),
            )
            terrain = folder / "terrain.obj" if (folder / "terrain.obj").is_file() else None
    root = export_rollouts(
        env_id,
        args.episodes,
        args.out,
        policy=policy,
        seed=args.seed,
        max_steps=args.max_steps,
        card=card,
        terrain_mesh=terrain,
        mode=_mode(args),
        render=args.video,
        progress=progress_default(),
    )
    return _info_of(root)


def _load_policy(path: Path):
    """The ``--policy`` file as a callable, read before anything is written; any failure to read
    it is one line naming the file."""

    if not path.is_file():
        raise InvalidConfig(f"--policy {path}: no such file (a .onnx or a stable-baselines3 .zip)")
    if path.stat().st_size == 0:
        raise InvalidConfig(f"--policy {path}: the file is empty")
    try:
        return load_policy(path)
    except MeshMimicError:
        raise
    except Exception as exc:  # onnxruntime, zipfile, torch and pickle errors of a corrupt file
        kind = {".onnx": "an ONNX model", ".zip": "a stable-baselines3 PPO .zip"}.get(
            path.suffix, "a policy"
        )
        raise InvalidConfig(
            f"--policy {path}: cannot be read as {kind}: {type(exc).__name__}: "
            f"{str(exc).splitlines()[0][:200] if str(exc) else ''}"
        ) from exc


def _clip(args) -> int:

    given = [args.clip is not None, args.scene is not None, args.all_scenes]
    if sum(given) != 1:
        raise InvalidConfig("give exactly one of CLIP.npz, --scene NAME, --all-scenes")
    if args.all_scenes:
        names = list_scenes()
        if not names:
            raise InvalidConfig(f"--all-scenes: no built scene under {datasets_root()}")
        for scene in names:
            export_scene_clip(
                scene_dir(scene), args.out / scene, mode=_mode(args), command=_command_line(args)
            )
            _info_of(args.out / scene)
        return 0
    if args.scene:
        root = export_scene_clip(
            scene_dir(args.scene), args.out, mode=_mode(args), command=_command_line(args)
        )
    else:
        root = export_clip(
            Clip.load(args.clip),
            args.out,
            mode=_mode(args),
            terrain_mesh=args.terrain,
            scene=args.scene_name or "",
        )
    return _info_of(root)


def _info_of(root) -> int:
    data = load_lerobot(root)
    print(
        json.dumps(
            {
                "root": str(root),
                "episodes": data.num_episodes,
                "frames": data.num_frames,
                "fps": data.fps,
                "tasks": list(data.tasks),
                "features": list(data.features),
            },
            indent=2,
        )
    )
    return 0


def _info(args) -> int:
    return _info_of(args.root)


def _mjlab(args) -> int:
    from meshmimic_envs.export.mjlab import export_mjlab_scene

    root = export_mjlab_scene(
        args.scene, args.out, overwrite=args.overwrite, command=_command_line(args)
    )
    doc = json.loads((root / "mjlab_scene.json").read_text())
    print(
        json.dumps(
            {
                "root": str(root),
                "scene": doc["scene"],
                "frames": doc["num_frames"],
                "fps": doc["fps"],
                "geoms": [g["name"] for g in doc["geoms"]],
                "files": sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()),
            },
            indent=2,
        )
    )
    return 0


def _out_options(p, *, required: bool = True) -> None:
    p.add_argument(
        "--out", required=required, type=out_path(file=False), help="dataset folder to write"
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument("--overwrite", action="store_true", help="replace an existing dataset at --out")
    g.add_argument("--append", action="store_true", help="add the episodes to the dataset at --out")


def _rollout_options(r, *, required: bool) -> None:
    which = r.add_mutually_exclusive_group(required=required)
    which.add_argument(
        "--scene", help="scene name, e.g. CB2 (env MeshMimic-<SCENE>-v0, card from its scene.json)"
    )
    which.add_argument("--env", help="any registered Gymnasium env id instead of a scene")
    r.add_argument(
        "--episodes",
        type=positive_int(MAX_EPISODES),
        required=required,
        help=f"number of episodes, 1..{MAX_EPISODES}",
    )
    r.add_argument(
        "--policy",
        help="policy: an .onnx file, a stable-baselines3 .zip, a bundle folder, 'reference' (the "
        "reference replay) or 'zero'; default: the scene's committed policy bundle if it has one "
        "(assets/policies), else the reference replay",
    )
    r.add_argument(
        "--seed", type=SEED, default=0, help="seed of the first episode's reset (then +1 each)"
    )
    r.add_argument(
        "--max-steps",
        type=positive_int(),
        default=None,
        help="cut episodes after this many control steps (>= 1)",
    )
    r.add_argument(
        "--video", action="store_true", help="also record env.render() frames as an mp4 video"
    )
    _out_options(r, required=required)


def _export_without_action(args) -> int:
    """``meshmimic export --scene CB2 --episodes 10 --out DIR``: the short ``export rollouts``."""
    missing = [
        flag
        for flag, ok in (
            ("--scene or --env", args.scene or args.env),
            ("--episodes", args.episodes is not None),
            ("--out", args.out),
        )
        if not ok
    ]
    if missing:
        raise InvalidConfig(
            "give an ACTION (rollouts, clip, info) or the rollouts options; "
            f"missing {', '.join(missing)}"
        )
    args.export_command = "rollouts"
    return _rollouts(args)


def register(sub) -> None:
    p = sub.add_parser(
        "export",
        help="write LeRobot v3.0 datasets (rollouts, reference clips) without the hub",
        description="Without an ACTION, the options are those of `export rollouts`.",
    )
    _rollout_options(p, required=False)
    p.set_defaults(func=_export_without_action)
    s = p.add_subparsers(dest="export_command", metavar="ACTION")

    r = s.add_parser(
        "rollouts", help="policy rollouts of MeshMimic-<SCENE>-v0 as a LeRobot dataset"
    )
    _rollout_options(r, required=True)
    r.set_defaults(func=_rollouts)

    c = s.add_parser(
        "clip", help="a reference clip (clip.npz or a built scene's) as a LeRobot episode"
    )
    c.add_argument("clip", nargs="?", type=Path, help="a clip .npz")
    c.add_argument(
        "--scene", help="export datasets/<SCENE>/clip.npz with its terrain mesh and card"
    )
    c.add_argument(
        "--all-scenes",
        action="store_true",
        help="export every built scene's clip, each into OUT/<SCENE>/",
    )
    c.add_argument("--terrain", type=Path, help="terrain .obj to ship with a CLIP.npz")
    c.add_argument(
        "--scene-name",
        type=name("--scene-name"),
        help="scene name written into the task and card of a CLIP.npz",
    )
    _out_options(c)
    c.set_defaults(func=_clip)

    m = s.add_parser(
        "mjlab",
        help="a built scene as an mjlab scene folder (motion.npz, terrain geoms, card, start pose)",
        description="Write the folder the mjlab task package (integrations/mjlab) reads: "
        "motion.npz at 50 Hz, terrain.xml + meshes/, mjlab_scene.json, scene.json.",
    )
    m.add_argument("--scene", required=True, help="scene name (e.g. CB2) or a scene folder")
    m.add_argument("--out", required=True, type=Path, help="folder to write")
    m.add_argument(
        "--overwrite", action="store_true", help="replace an existing mjlab scene folder at --out"
    )
    m.set_defaults(func=_mjlab)

    i = s.add_parser("info", help="check a LeRobot dataset and print its summary")
    i.add_argument("root", type=Path, help="dataset folder")
    i.set_defaults(func=_info)
