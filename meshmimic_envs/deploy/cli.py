"""``meshmimic export-policy`` and ``meshmimic deploy``: bundle a policy, run it (sim2sim, G1)."""

from __future__ import annotations

import contextlib
import json
import logging
import sys
from pathlib import Path

from meshmimic_envs.atomic import write_text_atomic
from meshmimic_envs.clips import Clip
from meshmimic_envs.deploy.backends.dds_sim import DdsSimCfg, start_simulator
from meshmimic_envs.deploy.backends.mujoco_sim import SimCfg
from meshmimic_envs.deploy.backends.unitree_sdk2 import LockstepSdk2Backend, UnitreeSdk2Backend
from meshmimic_envs.deploy.bundle import g1_metadata, load_bundle
from meshmimic_envs.deploy.controller import ControllerCfg, G1Controller, Mode
from meshmimic_envs.deploy.observation import reference_state
from meshmimic_envs.deploy.safety import SafetyCfg
from meshmimic_envs.errors import InvalidBundle, InvalidConfig
from meshmimic_envs.scenes import load_scene


def _load_clip(spec: str):
    """A clip from a ``.npz`` path or a scene name."""

    if spec.endswith(".npz") or Path(spec).is_file():
        return Clip.load(spec), Path(spec).stem

    return load_scene(spec).clip, spec


def _export(args) -> int:
    from meshmimic_envs.deploy.export import export_policy, export_reference_replay

    if args.replay:
        clip, clip_id = _load_clip(args.checkpoint)
        out = export_reference_replay(
            clip, args.out, clip_id=args.clip_id or clip_id, state_estimation=not args.no_state_est
        )
    else:
        meta = None
        if args.clip_id or args.no_state_est:
            meta = g1_metadata(
                state_estimation=not args.no_state_est,
                clip_id=args.clip_id or "",
                source=str(args.checkpoint),
            )
        out = export_policy(args.checkpoint, None, meta, args.out)
    meta = json.loads((Path(out) / "metadata.json").read_text())
    print(
        json.dumps(
            {
                "bundle": str(out),
                "clip_id": meta["clip_id"],
                "observation_dim": meta["observation_dim"],
                "export_check": meta["export_check"],
            },
            indent=2,
        )
    )
    return 0


DEPLOY_DEFAULTS_FILE = "deploy.json"
"""Optional file in a bundle: the ``meshmimic deploy`` flags that work for it, per backend
(``{"sim2sim": {"start_frame": 50, ...}, "unitree": {...}}``); flags given on the command line win.
"""
BUILTIN_DEFAULTS = {
    "stand_up": None,  # min(2 s, duration / 4): the policy always gets most of the run
    "start_frame": 0,
    "loop": None,
    "sim_start": "rest",
    "scene": None,
    "stand_up_kp_scale": 8.0,
    "stand_up_kd_scale": 2.0,
    "command_hz": None,  # 50 Hz for a lockstep sim2sim, 500 Hz otherwise
    "stale_timeout": 0.05,
    "max_tilt": 1.0,
    "sync": "lockstep",
    "sim_kp_scale": 1.0,
    "sim_kd_scale": 1.0,
    "sim_friction": 0.8,
    "sim_delay": 0.004,
}
SIM2SIM_ONLY = (
    "sim_start",
    "scene",
    "sync",
    "sim_kp_scale",
    "sim_kd_scale",
    "sim_friction",
    "sim_delay",
)
REALTIME_FACTOR_MIN = 0.9
"""A realtime sim2sim below this real-time factor did not keep up."""


def bundle_deploy_defaults(folder: str | Path, backend: str) -> dict:
    """The flags a bundle's ``deploy.json`` gives for ``backend`` (``sim2sim``/``unitree``).

    Raises:
        InvalidBundle: unreadable JSON, an unknown flag or backend, a sim2sim-only flag for the
            robot.
    """

    path = Path(folder) / DEPLOY_DEFAULTS_FILE
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InvalidBundle(f"{path}: not readable JSON ({exc})") from exc
    if not isinstance(data, dict) or not set(data) <= {"sim2sim", "unitree", "comment"}:
        raise InvalidBundle(
            f"{path}: needs an object with keys 'sim2sim' and/or 'unitree' (and 'comment')"
        )
    flags = data.get(backend, {})
    if not isinstance(flags, dict):
        raise InvalidBundle(f"{path}: {backend!r} must be an object of deploy flags")
    allowed = set(BUILTIN_DEFAULTS) - (set(SIM2SIM_ONLY) if backend == "unitree" else set())
    unknown = sorted(set(flags) - allowed)
    if unknown:
        raise InvalidBundle(
            f"{path}: unknown {backend} deploy flags {unknown}; valid: {sorted(allowed)}"
        )
    return flags


def resolve_deploy_flags(args) -> tuple[dict, dict]:
    """``(flags, sources)``: each deploy flag from the command line, else the bundle's
    ``deploy.json``, else the built-in default (auto values resolved); ``sources`` names where the
    non-command-line ones came from."""

    bundle_flags = bundle_deploy_defaults(args.bundle, args.backend)
    flags, sources = {}, {}
    for name, default in BUILTIN_DEFAULTS.items():
        given = getattr(args, name)
        if given is not None:
            flags[name] = given
        elif name in bundle_flags:
            flags[name], sources[name] = bundle_flags[name], DEPLOY_DEFAULTS_FILE
        else:
            flags[name] = default
    if flags["stand_up"] is None:
        flags["stand_up"] = min(2.0, args.duration / 4)
        sources["stand_up"] = "min(2 s, duration / 4)"
    if flags["command_hz"] is None:
        lockstep = args.backend == "sim2sim" and flags["sync"] == "lockstep"
        flags["command_hz"] = 50.0 if lockstep else 500.0
        sources["command_hz"] = "lockstep sim2sim" if lockstep else "the G1's 500 Hz"
    if not args.duration > 0:
        raise InvalidConfig(f"--duration {args.duration} must be > 0 s")
    if not 0 <= flags["stand_up"] < args.duration:
        raise InvalidConfig(
            f"--stand-up {flags['stand_up']} s must be >= 0 and shorter than --duration "
            f"{args.duration} s, or the policy never runs"
        )
    if flags["loop"] is not None:
        flags["loop"] = tuple(int(x) for x in flags["loop"])
    return flags, sources


def realtime_warnings(summary: dict, record: dict | None, flags: dict) -> list[str]:
    """What says that a ``--sync realtime`` sim2sim did not keep up with the wall clock: a
    simulator under ``REALTIME_FACTOR_MIN`` x real time, or controller ticks later than the stale
    timeout."""
    if record is None or record.get("sync") != "realtime":
        return []
    rtf = record.get("real_time_factor", 1.0)
    late_ms = summary.get("max_tick_lateness_ms", 0.0)
    if rtf >= REALTIME_FACTOR_MIN and late_ms <= 1e3 * flags.get("stale_timeout", 0.05):
        return []
    return [
        f"realtime sim2sim could not keep up on this machine: the simulator ran at {rtf:.2f} x "
        f"real time and controller ticks were up to {late_ms:.0f} ms late, so the robot got late "
        "commands and stale states; rerun with --sync lockstep (physics advances per command, "
        "independent of the machine's load)"
    ]


def _deploy(args) -> int:

    logging.basicConfig(
        level=logging.INFO,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
        stream=sys.stderr,
    )
    log = logging.getLogger("meshmimic.deploy")
    bundle = load_bundle(args.bundle)
    f, sources = resolve_deploy_flags(args)
    if sources:
        log.info(
            "deploy flags not given: %s",
            ", ".join(f"{k}={f[k]} ({v})" for k, v in sorted(sources.items())),
        )
    clip = _load_clip(args.clip)[0] if args.clip else None
    safety = SafetyCfg(stale_timeout_s=f["stale_timeout"], max_tilt_rad=f["max_tilt"])
    cfg = ControllerCfg(
        stand_up_s=f["stand_up"],
        stand_up_kp_scale=f["stand_up_kp_scale"],
        stand_up_kd_scale=f["stand_up_kd_scale"],
        command_hz=f["command_hz"],
        safety=safety,
        start_frame=f["start_frame"],
        loop=f["loop"],
    )
    sim_proc = None
    if args.backend == "sim2sim":
        ref = clip if clip is not None else bundle.clip
        if ref is None:
            ref = load_scene(bundle.metadata.clip_id).clip
        sim_cfg = DdsSimCfg(
            sim=SimCfg(
                kp_scale=f["sim_kp_scale"],
                kd_scale=f["sim_kd_scale"],
                foot_friction=f["sim_friction"],
                motor_delay_s=f["sim_delay"],
            ),
            domain_id=args.domain if args.domain is not None else 1,
            interface=args.interface,
            sync=f["sync"],
            lockstep_command_hz=f["command_hz"],
        )

        qpos0, qvel0 = reference_state(ref, bundle.metadata.control_hz, f["start_frame"])
        qvel0 = qvel0 if f["sim_start"] == "reference" else None
        sim_proc = start_simulator(sim_cfg, qpos0, scene=f["scene"], qvel0=qvel0)
        domain = sim_cfg.domain_id
    else:
        domain = args.domain if args.domain is not None else 0

    # the SDK prints reader errors to stdout (from DDS threads): keep stdout for the JSON summary
    record = error = None
    mocap = bundle.metadata.state_estimation
    with contextlib.redirect_stdout(sys.stderr):
        try:
            if args.backend == "sim2sim" and f["sync"] == "lockstep":
                backend = LockstepSdk2Backend(
                    args.interface, domain, command_hz=f["command_hz"], mocap=mocap
                )
            else:
                backend = UnitreeSdk2Backend(args.interface, domain, mocap=mocap)
            try:
                backend.wait_for_state(args.wait)
                controller = G1Controller(bundle, backend, clip=clip, cfg=cfg)
                try:
                    summary = controller.run(args.duration)
                except KeyboardInterrupt:
                    if controller.mode != Mode.ESTOP:
                        controller.estop("keyboard interrupt")
                    summary = controller.summary()
                except Exception as exc:  # the controller has sent damping
                    summary, error = controller.summary(), f"{type(exc).__name__}: {exc}"
            finally:
                backend.close()
        finally:
            if sim_proc is not None:
                record = sim_proc.stop()
    summary["dds"] = {
        "domain": domain,
        "interface": args.interface,
        "commands_sent": backend.commands_sent,
        "states_received": backend.states_received,
        "bad_state_crc": backend.bad_state_crc,
    }
    if hasattr(backend, "sync_losses"):  # lockstep: waits for the simulator that timed out
        summary["dds"]["lockstep_sync_losses"] = backend.sync_losses
    summary["flags"] = {k: list(v) if isinstance(v, tuple) else v for k, v in f.items()}
    if record is not None:
        summary["sim"] = record
    warnings = realtime_warnings(summary, record, f)
    if warnings:
        summary["warnings"] = warnings
    if error is not None:
        summary["error"] = error
    text = json.dumps(summary, indent=2)
    if args.summary:
        write_text_atomic(args.summary, text + "\n")
    print(text)
    for w in warnings:
        print(f"meshmimic deploy: warning: {w}", file=sys.stderr)
    if error is not None:
        print(
            f"meshmimic deploy: error: the backend failed ({error}); the controller sent damping "
            f"and stopped in {summary['final_state']}",
            file=sys.stderr,
        )
        return 1
    return 0


def register(sub) -> None:
    p = sub.add_parser(
        "export-policy",
        help="export a trained actor (SB3 checkpoint) or a reference replay "
        "as an ONNX policy bundle",
    )
    p.add_argument(
        "checkpoint", help="SB3 run folder or model.zip; with --replay a scene name or clip.npz"
    )
    p.add_argument(
        "--out", required=True, help="bundle folder to write (policy.onnx + metadata.json)"
    )
    p.add_argument(
        "--replay", action="store_true", help="bundle the reference-replay policy of a clip"
    )
    p.add_argument(
        "--clip-id", default="", help="scene the policy tracks (default: from the checkpoint)"
    )
    p.add_argument(
        "--no-state-est", action="store_true", help="a -NoStateEst policy (no torso position)"
    )
    p.set_defaults(func=_export)

    d = sub.add_parser(
        "deploy", help="run a policy bundle on the sim2sim simulator or a Unitree G1 over DDS"
    )
    d.add_argument("--bundle", required=True, help="policy bundle folder")
    d.add_argument(
        "--backend",
        choices=("sim2sim", "unitree"),
        required=True,
        help="sim2sim: start the MuJoCo simulator on DDS domain 1; unitree: the robot (domain 0)",
    )
    d.add_argument("--duration", type=float, default=10.0, help="seconds to run (default 10)")
    d.add_argument("--interface", default="lo", help="network interface of the robot (default lo)")
    d.add_argument(
        "--domain", type=int, default=None, help="DDS domain (default 1 sim2sim, 0 unitree)"
    )
    d.add_argument(
        "--clip", default=None, help="reference clip (.npz or scene) instead of the bundle's"
    )
    d.add_argument(
        "--scene",
        default=None,
        help="sim2sim terrain from this scene (default: the bundle's deploy.json, else flat)",
    )
    d.add_argument(
        "--stand-up",
        type=float,
        default=None,
        help="stand-up ramp, s (default: the bundle's deploy.json, else min(2, duration / 4); "
        "must be shorter than --duration)",
    )
    d.add_argument(
        "--start-frame",
        type=int,
        default=None,
        help="reference frame (policy rate) to stand up to and run from (default: the bundle's "
        "deploy.json, else 0); the sim2sim robot starts in that frame's pose",
    )
    d.add_argument(
        "--loop",
        type=int,
        nargs=2,
        metavar=("END", "PERIOD"),
        default=None,
        help="a clip of repeated gait cycles: at frame END go back PERIOD frames (one or more "
        "cycles) instead of holding the last frame",
    )
    d.add_argument(
        "--stand-up-kp-scale",
        type=float,
        default=None,
        help="stand-up stiffness x the bundle's kp (default 8; run uses the bundle's)",
    )
    d.add_argument(
        "--stand-up-kd-scale",
        type=float,
        default=None,
        help="stand-up damping x the bundle's kd (default 2)",
    )
    d.add_argument(
        "--command-hz",
        type=float,
        default=None,
        help="motor command rate, Hz (default 50 for a lockstep sim2sim, 500 otherwise)",
    )
    d.add_argument(
        "--stale-timeout",
        type=float,
        default=None,
        help="stale-state timeout, s, on the controller's clock (default 0.05)",
    )
    d.add_argument(
        "--max-tilt", type=float, default=None, help="tilt that triggers damping, rad (default 1)"
    )
    d.add_argument(
        "--sync",
        choices=("realtime", "lockstep"),
        default=None,
        help="sim2sim clock: lockstep (default: physics advances one command period per "
        "command, so the run does not depend on the machine's load) or realtime (the wall "
        "clock; says so when it cannot keep up)",
    )
    d.add_argument(
        "--sim-kp-scale", type=float, default=None, help="sim2sim: multiplier on commanded kp"
    )
    d.add_argument(
        "--sim-kd-scale", type=float, default=None, help="sim2sim: multiplier on commanded kd"
    )
    d.add_argument(
        "--sim-friction", type=float, default=None, help="sim2sim: foot friction (default 0.8)"
    )
    d.add_argument(
        "--sim-delay", type=float, default=None, help="sim2sim: motor delay, s (default 0.004)"
    )
    d.add_argument(
        "--sim-start",
        choices=("rest", "reference"),
        default=None,
        help="sim2sim: the robot starts in the clip's pose (at --start-frame) at rest (default), "
        "or moving with that frame's velocities like the env's reference-state initialisation "
        "(a clip that starts mid-stride; use with --stand-up 0)",
    )
    d.add_argument(
        "--wait", type=float, default=10.0, help="seconds to wait for the first LowState"
    )
    d.add_argument("--summary", default=None, help="also write the JSON summary to this file")
    d.set_defaults(func=_deploy)
