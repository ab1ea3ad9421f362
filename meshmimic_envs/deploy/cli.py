"""``meshmimic export-policy`` and ``meshmimic deploy``: bundle a policy, run it (sim2sim, G1)."""

from __future__ import annotations

import contextlib
import json
import logging
import sys
from pathlib import Path


def _load_clip(spec: str):
    """A clip from a ``.npz`` path or a scene name."""
    from meshmimic_envs.clips import Clip

    if spec.endswith(".npz") or Path(spec).is_file():
        return Clip.load(spec), Path(spec).stem
    from meshmimic_envs.scenes import load_scene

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
            from meshmimic_envs.deploy.bundle import g1_metadata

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


def _deploy(args) -> int:
    from meshmimic_envs.deploy.bundle import load_bundle
    from meshmimic_envs.deploy.controller import ControllerCfg, G1Controller
    from meshmimic_envs.deploy.safety import SafetyCfg

    logging.basicConfig(
        level=logging.INFO,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
        stream=sys.stderr,
    )
    bundle = load_bundle(args.bundle)
    clip = _load_clip(args.clip)[0] if args.clip else None
    safety = SafetyCfg(stale_timeout_s=args.stale_timeout, max_tilt_rad=args.max_tilt)
    cfg = ControllerCfg(
        stand_up_s=args.stand_up,
        stand_up_kp_scale=args.stand_up_kp_scale,
        stand_up_kd_scale=args.stand_up_kd_scale,
        command_hz=args.command_hz,
        safety=safety,
        start_frame=args.start_frame,
        loop=tuple(args.loop) if args.loop else None,
    )
    sim_proc = None
    if args.backend == "sim2sim":
        from meshmimic_envs.deploy.backends.dds_sim import DdsSimCfg, start_simulator
        from meshmimic_envs.deploy.backends.mujoco_sim import SimCfg

        ref = clip if clip is not None else bundle.clip
        if ref is None:
            from meshmimic_envs.scenes import load_scene

            ref = load_scene(bundle.metadata.clip_id).clip
        sim_cfg = DdsSimCfg(
            sim=SimCfg(
                kp_scale=args.sim_kp_scale,
                kd_scale=args.sim_kd_scale,
                foot_friction=args.sim_friction,
                motor_delay_s=args.sim_delay,
            ),
            domain_id=args.domain if args.domain is not None else 1,
            interface=args.interface,
            sync=args.sync,
            lockstep_command_hz=args.command_hz,
        )
        from meshmimic_envs.deploy.observation import reference_state

        qpos0, qvel0 = reference_state(ref, bundle.metadata.control_hz, args.start_frame)
        qvel0 = qvel0 if args.sim_start == "reference" else None
        sim_proc = start_simulator(sim_cfg, qpos0, scene=args.scene, qvel0=qvel0)
        domain = sim_cfg.domain_id
    else:
        domain = args.domain if args.domain is not None else 0
    from meshmimic_envs.deploy.backends.unitree_sdk2 import UnitreeSdk2Backend

    # the SDK prints reader errors to stdout (from DDS threads): keep stdout for the JSON summary
    record = None
    with contextlib.redirect_stdout(sys.stderr):
        try:
            backend = UnitreeSdk2Backend(
                args.interface, domain, mocap=bundle.metadata.state_estimation
            )
            try:
                backend.wait_for_state(args.wait)
                controller = G1Controller(bundle, backend, clip=clip, cfg=cfg)
                try:
                    summary = controller.run(args.duration)
                except KeyboardInterrupt:
                    controller.estop("keyboard interrupt")
                    summary = controller.summary()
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
    if record is not None:
        summary["sim"] = record
    text = json.dumps(summary, indent=2)
    if args.summary:
        Path(args.summary).write_text(text + "\n")
    print(text)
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
        "--scene", default=None, help="sim2sim terrain from this scene (default flat ground)"
    )
    d.add_argument("--stand-up", type=float, default=2.0, help="stand-up ramp, s (default 2)")
    d.add_argument(
        "--start-frame",
        type=int,
        default=0,
        help="reference frame (policy rate) to stand up to and run from (default 0); the "
        "sim2sim robot starts in that frame's pose",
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
        default=8.0,
        help="stand-up stiffness x the bundle's kp (default 8; run uses the bundle's)",
    )
    d.add_argument(
        "--stand-up-kd-scale",
        type=float,
        default=2.0,
        help="stand-up damping x the bundle's kd (default 2)",
    )
    d.add_argument(
        "--command-hz", type=float, default=500.0, help="motor command rate, Hz (default 500)"
    )
    d.add_argument(
        "--stale-timeout", type=float, default=0.05, help="stale-state watchdog, s (default 0.05)"
    )
    d.add_argument(
        "--max-tilt", type=float, default=1.0, help="tilt that triggers damping, rad (default 1)"
    )
    d.add_argument(
        "--sync",
        choices=("realtime", "lockstep"),
        default="realtime",
        help="sim2sim clock: realtime, or lockstep (physics advances per received command)",
    )
    d.add_argument(
        "--sim-kp-scale", type=float, default=1.0, help="sim2sim: multiplier on commanded kp"
    )
    d.add_argument(
        "--sim-kd-scale", type=float, default=1.0, help="sim2sim: multiplier on commanded kd"
    )
    d.add_argument(
        "--sim-friction", type=float, default=0.8, help="sim2sim: foot friction (default 0.8)"
    )
    d.add_argument(
        "--sim-delay", type=float, default=0.004, help="sim2sim: motor delay, s (default 0.004)"
    )
    d.add_argument(
        "--sim-start",
        choices=("rest", "reference"),
        default="rest",
        help="sim2sim: the robot starts in the clip's pose (at --start-frame) at rest (default), "
        "or moving with that frame's velocities like the env's reference-state initialisation "
        "(a clip that starts mid-stride; use with --stand-up 0)",
    )
    d.add_argument(
        "--wait", type=float, default=10.0, help="seconds to wait for the first LowState"
    )
    d.add_argument("--summary", default=None, help="also write the JSON summary to this file")
    d.set_defaults(func=_deploy)
