"""``meshmimic capture synth``: synthetic monocular capture bundles made from the climbing mocap."""

from __future__ import annotations

import json

from meshmimic_envs.argtypes import SEED, number, out_path, positive_int
from meshmimic_envs.atomic import atomic_dir, write_text_atomic
from meshmimic_envs.capture.bundle import save_synthetic_truth
from meshmimic_envs.errors import InvalidConfig, NameNotFound
from meshmimic_envs.human.mocap import load_climb

MAX_IMAGE_SIDE = 4096
"""Largest image width or height, pixels."""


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


CLIMB_SEQUENCES = 5
"""The climbing sequences of holosoma-retargeting 0.1.0: climb/0 .. climb/4."""


def parse_sequence(text: str) -> int:
    """``"climb/N"`` -> ``N`` (0 <= N < 5)."""
    kind, _, num = text.partition("/")
    if kind != "climb" or not num.isdigit() or int(num) >= CLIMB_SEQUENCES:
        raise NameNotFound(
            "sequence", text, [f"climb/{i}" for i in range(CLIMB_SEQUENCES)], "--sequence"
        )
    return int(num)


def _synth(args) -> int:
    from meshmimic_envs.capture.synthetic import CameraCfg, climb_capture

    sequence, frames = parse_sequence(args.sequence), parse_frames(args.frames)
    out = args.out
    if out.is_dir() and any(out.iterdir()) and not (out / "bundle.json").is_file():
        # the bundle replaces --out as a whole: never a folder that is not a capture bundle
        raise InvalidConfig(f"--out {out}: exists and is not a capture bundle; give a new folder")
    if frames is not None:
        total = load_climb(sequence).num_frames
        if frames[1] > total:
            raise InvalidConfig(
                f"--frames {args.frames}: climb/{sequence} has {total} mocap frames; B must be "
                f"<= {total}"
            )
    cam = CameraCfg(width=args.width, height=args.height)
    bundle, motion, terrain, truth = climb_capture(
        sequence,
        frames=frames,
        fps=args.fps,
        noise=args.noise,
        scale=args.scale,
        seed=args.seed,
        cam=cam,
        rgb=args.rgb,
    )
    if bundle.num_frames < 2:
        raise InvalidConfig(
            f"--frames {args.frames} at --fps {args.fps:g}: {bundle.num_frames} video frame(s); "
            "a capture needs at least 2"
        )
    summary = {
        "out": str(args.out),
        "frames": bundle.num_frames,
        "image_size": list(bundle.image_size),
        "scale_m_per_unit": truth["scale"],
        "command": vars(args) | {"func": None},
    }
    with atomic_dir(args.out) as tmp:  # the bundle appears whole, truth included, or not at all
        bundle.save(tmp)
        save_synthetic_truth(tmp, motion, terrain, truth)
        write_text_atomic(tmp / "synth_config.json", json.dumps(summary, indent=1, default=str))
    print(json.dumps({k: v for k, v in summary.items() if k != "command"}))
    return 0


def register(sub) -> None:

    p = sub.add_parser("capture", help="capture bundles (synthetic monocular captures)")
    s = p.add_subparsers(dest="capture_command", metavar="ACTION", required=True)
    q = s.add_parser(
        "synth", help="render a synthetic capture bundle of a climbing sequence, with truth"
    )
    q.add_argument("--sequence", required=True, help="climb/N with N in 0..4")
    q.add_argument("--out", required=True, type=out_path(file=False), help="bundle folder to write")
    q.add_argument("--frames", default=None, help="A:B mocap frames (120 Hz) to use (default: all)")
    q.add_argument(
        "--fps",
        type=number(float, low=0.0, low_open=True, high=120.0),
        default=30.0,
        help="video frame rate, Hz, in (0, 120] (the mocap's rate) (default 30)",
    )
    q.add_argument(
        "--scale",
        type=number(float, low=0.0, low_open=True, high=1e3),
        default=None,
        help="unknown depth scale k, scene units per metre, in (0, 1000] (default: drawn from "
        "U(0.6, 1.6))",
    )
    q.add_argument(
        "--seed", type=SEED, default=0, help="seed of the camera path and the corruptions"
    )
    q.add_argument(
        "--noise",
        default="medium",
        choices=("none", "low", "medium", "high"),
        help="corruption preset (default medium)",
    )
    side = positive_int(MAX_IMAGE_SIDE)
    q.add_argument("--width", type=side, default=320, help="image width, pixels (default 320)")
    q.add_argument("--height", type=side, default=240, help="image height, pixels (default 240)")
    q.add_argument("--rgb", action="store_true", help="also render colour images")
    q.set_defaults(func=_synth)
