"""``meshmimic capture synth``: synthetic monocular capture bundles made from the climbing mocap."""

from __future__ import annotations

import json

from meshmimic_envs.errors import InvalidConfig, NameNotFound


def parse_frames(text: str | None) -> tuple[int, int] | None:
    """``"A:B"`` -> ``(A, B)`` (mocap frames at 120 Hz)."""
    if not text:
        return None
    try:
        a, b = (int(x) for x in text.split(":"))
    except ValueError:
        raise InvalidConfig(f"--frames must be A:B with integers, got {text!r}") from None
    if not 0 <= a < b:
        raise InvalidConfig(f"--frames A:B needs 0 <= A < B, got {text!r}")
    return a, b


def parse_sequence(text: str) -> int:
    """``"climb/N"`` -> ``N``."""
    kind, _, num = text.partition("/")
    if kind != "climb" or not num.isdigit():
        raise NameNotFound("sequence", text, [f"climb/{i}" for i in range(5)])
    return int(num)


def _synth(args) -> int:
    from meshmimic_envs.capture.bundle import save_truth
    from meshmimic_envs.capture.synthetic import CameraCfg, climb_capture

    cam = CameraCfg(width=args.width, height=args.height)
    bundle, motion, terrain, truth = climb_capture(
        parse_sequence(args.sequence),
        frames=parse_frames(args.frames),
        fps=args.fps,
        noise=args.noise,
        scale=args.scale,
        seed=args.seed,
        cam=cam,
        rgb=args.rgb,
    )
    bundle.save(args.out)
    save_truth(
        args.out,
        motion=motion,
        terrain_mesh=terrain.mesh(),
        scale=truth["scale"],
        cam_to_world=truth["cam_to_world"],
        ray_error=truth["ray_error"],
        terrain=terrain,
    )
    summary = {
        "out": str(args.out),
        "frames": bundle.num_frames,
        "image_size": list(bundle.image_size),
        "scale_m_per_unit": truth["scale"],
        "command": vars(args) | {"func": None},
    }
    (args.out / "synth_config.json").write_text(json.dumps(summary, indent=1, default=str))
    print(json.dumps({k: v for k, v in summary.items() if k != "command"}))
    return 0


def register(sub) -> None:
    from pathlib import Path

    p = sub.add_parser("capture", help="capture bundles (synthetic monocular captures)")
    s = p.add_subparsers(dest="capture_command", metavar="ACTION", required=True)
    q = s.add_parser(
        "synth", help="render a synthetic capture bundle of a climbing sequence, with truth"
    )
    q.add_argument("--sequence", required=True, help="climb/N with N in 0..4")
    q.add_argument("--out", required=True, type=Path, help="bundle folder to write")
    q.add_argument("--frames", default=None, help="A:B mocap frames (120 Hz) to use (default: all)")
    q.add_argument("--fps", type=float, default=30.0, help="video frame rate, Hz (default 30)")
    q.add_argument(
        "--scale",
        type=float,
        default=None,
        help="unknown depth scale k, scene units per metre (default: drawn from U(0.6, 1.6))",
    )
    q.add_argument(
        "--seed", type=int, default=0, help="seed of the camera path and the corruptions"
    )
    q.add_argument(
        "--noise",
        default="medium",
        choices=("none", "low", "medium", "high"),
        help="corruption preset (default medium)",
    )
    q.add_argument("--width", type=int, default=320, help="image width, pixels (default 320)")
    q.add_argument("--height", type=int, default=240, help="image height, pixels (default 240)")
    q.add_argument("--rgb", action="store_true", help="also render colour images")
    q.set_defaults(func=_synth)
