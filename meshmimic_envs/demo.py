"""``meshmimic demo``: the main job a new user runs first (about a minute on 2 cores).

1. fetches the third-party assets (G1 model, real climbing mocap) into the cache;
2. writes a picture of a real climbing sequence over its boxes beside the G1 (``climb_and_g1.png``);
3. rolls out the committed trained policy (``assets/policies/walk1-nostateest-frame0``, the Walk1
   bundle that walks the whole clip from frame 0) in ``MeshMimic-Walk1-NoStateEst-v0`` from the
   reference state of frame 0 over the whole clip (12 s), and writes an mp4 of the robot walking
   with its reference as a translucent ghost (``Walk1_policy.mp4``) and a plot of the per-step
   tracking reward (``Walk1_reward.png``);
4. replays a terrain scene's reference clip on its terrain (``CB2_reference.mp4``): the motion a
   policy for that scene must learn (the terrain scenes' committed policies do not track yet).

Each stage prints what it does; the long ones show a tqdm bar on a terminal (``--no-progress``).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

import meshmimic_envs  # noqa: F401  (registers the envs)
from meshmimic_envs import assets
from meshmimic_envs.argtypes import number
from meshmimic_envs.assets import climb_box_files
from meshmimic_envs.atomic import atomic_path, write_json_atomic
from meshmimic_envs.envs.registration import env_id
from meshmimic_envs.errors import InvalidBundle
from meshmimic_envs.human import load_climb
from meshmimic_envs.progress import add_progress_flag, resolve

_BONES = (
    ("pelvis", "spine"),
    ("spine", "head"),
    ("spine", "left_shoulder"),
    ("left_shoulder", "left_elbow"),
    ("left_elbow", "left_hand"),
    ("spine", "right_shoulder"),
    ("right_shoulder", "right_elbow"),
    ("right_elbow", "right_hand"),
    ("pelvis", "left_hip"),
    ("left_hip", "left_knee"),
    ("left_knee", "left_ankle"),
    ("left_ankle", "left_toe"),
    ("pelvis", "right_hip"),
    ("right_hip", "right_knee"),
    ("right_knee", "right_ankle"),
    ("right_ankle", "right_toe"),
)


def render_g1_pose(qpos: np.ndarray, width: int = 480, height: int = 640) -> np.ndarray:
    """An RGB image (H, W, 3) of the G1 at ``qpos`` on a floor, lit, seen from the front-left."""
    import mujoco

    from meshmimic_envs.robots import g1

    spec = g1.g1_spec(actuators=False)
    spec.worldbody.add_light(pos=[1.5, -1.5, 3.0], dir=[-0.4, 0.4, -1.0], diffuse=[0.8, 0.8, 0.8])
    spec.worldbody.add_light(pos=[-1.0, 1.0, 3.0], dir=[0.3, -0.3, -1.0], diffuse=[0.4, 0.4, 0.4])
    spec.worldbody.add_geom(
        type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.05], rgba=[0.85, 0.87, 0.9, 1]
    )
    spec.visual.global_.offwidth, spec.visual.global_.offheight = max(width, 640), max(height, 480)
    model = spec.compile()
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_forward(model, data)
    cam = mujoco.MjvCamera()
    cam.lookat[:] = [qpos[0], qpos[1], 0.7]
    cam.distance, cam.azimuth, cam.elevation = 2.4, 150.0, -12.0
    with mujoco.Renderer(model, height, width) as renderer:
        renderer.update_scene(data, camera=cam)
        return renderer.render()


def _box_faces(vertices: np.ndarray, faces: np.ndarray):
    return [vertices[f] for f in faces]


def picture_climb_and_g1(sequence: int, out_png: Path) -> dict:
    """Write a figure: the real climbing sequence's skeleton over its boxes (left) and the G1
    (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import trimesh
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from meshmimic_envs.robots import g1

    motion = load_climb(sequence)
    fig = plt.figure(figsize=(13, 6.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    for path in climb_box_files(sequence):
        mesh = trimesh.load(path, force="mesh")
        ax.add_collection3d(
            Poly3DCollection(
                _box_faces(mesh.vertices, mesh.faces),
                alpha=0.25,
                facecolor="tab:orange",
                edgecolor="k",
                linewidths=0.3,
            )
        )
    frames = np.linspace(0, motion.num_frames - 1, 9).astype(int)
    colors = plt.cm.viridis(np.linspace(0, 1, len(frames)))
    for c, f in zip(colors, frames, strict=True):
        for a, b in _BONES:
            pa, pb = motion.part(a)[f], motion.part(b)[f]
            ax.plot(*zip(pa, pb, strict=True), color=c, lw=1.5)
    pelvis = motion.part("pelvis")
    ax.plot(pelvis[:, 0], pelvis[:, 1], pelvis[:, 2], color="tab:red", lw=0.8, label="pelvis path")
    lo, hi = motion.positions.reshape(-1, 3).min(0), motion.positions.reshape(-1, 3).max(0)
    span = (hi - lo).max() / 2
    mid = (hi + lo) / 2
    ax.set_xlim(mid[0] - span, mid[0] + span)
    ax.set_ylim(mid[1] - span, mid[1] + span)
    ax.set_zlim(0, 2 * span)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(loc="upper left")
    ax.set_title(
        f"real mocap: climbing sequence {sequence} "
        f"({motion.num_frames} frames at {motion.fps:.0f} Hz)"
    )
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.imshow(render_g1_pose(g1.default_qpos()))
    ax2.set_axis_off()
    ax2.set_title("Unitree G1 (29 DoF, mjlab 1.6.0 model), default stance")
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return {
        "picture": str(out_png),
        "sequence": sequence,
        "frames": motion.num_frames,
        "human_height_m": round(motion.height(), 3),
    }


DEFAULT_POLICY = (
    Path(__file__).resolve().parents[1] / "assets" / "policies" / "walk1-nostateest-frame0"
)
"""The committed Walk1 policy bundle that walks the whole clip from frame 0 (a checkout or an
editable install)."""
DEFAULT_START_FRAME = 0
"""The rollout starts in the reference state of this frame (the clip's start)."""
DEFAULT_SECONDS = 12.0
"""Rollout length, s: Walk1's whole clip (600 control steps)."""
VIDEO_SIZE = (320, 240)
"""Width, height of the demo's videos, pixels."""
VIDEO_STRIDE = 3
"""Render every 3rd control step (16.7 fps): software rendering (EGL on llvmpipe) costs about
0.17 s of CPU a frame here, for the G1's 393 k visual triangles drawn twice (robot and ghost),
whatever the size."""


def _ghost_at_robot(env) -> None:
    """Draw the reference ghost at the robot's horizontal position (its height and orientation
    stay the reference's), so that the video compares the poses: a ``-NoStateEst`` policy does not
    observe its global position and drifts from the reference's path (``drift_m`` in the
    summary), which would walk the ghost out of the picture."""
    from meshmimic_envs.envs.render import TrackingRenderer

    class _AlignedGhost(TrackingRenderer):
        def ghost_qpos(self, base) -> np.ndarray:
            ghost = np.array(base.ref.qpos[base.frame], dtype=float)
            ghost[:2] = base.data.qpos[base.qpos_slice][:2]
            return ghost

    base = env.unwrapped
    base._renderer = _AlignedGhost(base)


def _fast_rendering(env) -> None:
    """No multisampling in the offscreen buffer (4x by default): a third of the CPU per frame
    with software rendering (0.48 -> 0.17 s here). Shadows and reflections are already off."""
    env.unwrapped.model.vis.quality.offsamples = 0


def _say(text: str) -> None:
    print(f"[demo] {text}", flush=True)


def _bar(total: int, desc: str, progress: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="step", disable=not progress, leave=False)


def _write_mp4(path: Path, frames: list[np.ndarray], fps: float) -> None:
    import imageio.v2 as imageio

    with atomic_path(path) as tmp:
        imageio.mimsave(tmp, frames, fps=fps, format="FFMPEG", codec="libx264", macro_block_size=8)


def policy_rollout(
    bundle_dir: str | os.PathLike,
    out_dir: Path,
    *,
    start_frame: int = DEFAULT_START_FRAME,
    seconds: float = DEFAULT_SECONDS,
    stride: int = VIDEO_STRIDE,
    size: tuple[int, int] = VIDEO_SIZE,
    progress: bool = False,
) -> dict:
    """Roll out a policy bundle in its scene's env (play mode: no noise, no randomisation) from the
    reference state of ``start_frame``, and write ``<scene>_policy.mp4`` (every ``stride``-th
    control step, the reference as a ghost) and ``<scene>_reward.png``.

    The env is ``MeshMimic-<clip_id>-NoStateEst-v0`` for a bundle without state estimation (the
    Walk1 bundle), else ``-v0``; its ``policy`` observation is the bundle's input, checked by size.
    Returns the steps run, whether the robot fell (``terminated``) and the mean reward.

    Raises:
        InvalidBundle: an unreadable bundle, or one whose input size is not the env's.
    """
    import gymnasium as gym
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from meshmimic_envs.deploy.bundle import load_bundle

    bundle = load_bundle(bundle_dir)
    meta = bundle.metadata
    scene = meta.clip_id
    env_name = env_id(scene, state_estimation=meta.state_estimation)
    width, height = size
    env = gym.make(env_name, render_mode="rgb_array", play=True, width=width, height=height)
    base = env.unwrapped
    _fast_rendering(env)
    _ghost_at_robot(env)
    obs, _ = env.reset(seed=0, options={"frame": start_frame})
    start_xy = np.array(base.data.qpos[base.qpos_slice][:2])
    if obs["policy"].shape[-1] != meta.observation_dim:
        raise InvalidBundle(
            f"{bundle_dir}: the policy takes {meta.observation_dim} inputs, {env_name} observes "
            f"{obs['policy'].shape[-1]}"
        )
    hz = meta.control_hz
    steps = min(int(round(seconds * hz)), base.ref.num_frames - 1 - start_frame)
    frames, rewards, terms = [env.render()], [], {}
    terminated = truncated = False
    with _bar(steps, f"{scene} policy", progress) as bar:
        for step in range(steps):
            obs, reward, terminated, truncated, info = env.step(
                bundle.act(obs["policy"]).astype(np.float32)
            )
            rewards.append(float(reward))
            for k, v in info.items():
                if k.startswith("reward_"):
                    terms.setdefault(k[7:], []).append(v)
            if step % stride == stride - 1:
                frames.append(env.render())
            bar.update()
            if terminated or truncated:
                break
    end_frame = int(base.frame)
    ref_xy = base.ref.qpos[min(end_frame, base.ref.num_frames - 1), :2]
    end_xy = base.data.qpos[base.qpos_slice][:2]
    drift = float(np.linalg.norm(end_xy - ref_xy))
    walked = float(np.linalg.norm(end_xy - start_xy))
    env.close()
    video = out_dir / f"{scene}_policy.mp4"
    _write_mp4(video, frames, fps=hz / stride)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    t = start_frame / hz + np.arange(len(rewards)) / hz
    ax.plot(t, rewards, color="k", lw=2, label="total")
    for k, v in terms.items():
        ax.plot(t, v, lw=0.8, label=k)
    ax.set_xlabel("reference time (s)")
    ax.set_ylabel("reward per step")
    ax.set_title(f"{env_name}: the {Path(bundle_dir).name} policy, play mode", fontsize=9)
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()

    plot = out_dir / f"{scene}_reward.png"
    with atomic_path(plot) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return {
        "policy": str(bundle_dir),
        "env_id": env_name,
        "policy_video": str(video),
        "reward_plot": str(plot),
        "start_frame": int(start_frame),
        "end_frame": end_frame,
        "steps": len(rewards),
        "seconds": round(len(rewards) / hz, 2),
        "fell": bool(terminated),
        "walked_m": round(walked, 3),
        "drift_m": round(drift, 3),
        "mean_reward": float(np.mean(rewards)) if rewards else float("nan"),
    }


def reference_video(
    scene: str,
    out_dir: Path,
    *,
    stride: int = VIDEO_STRIDE,
    max_seconds: float = 8.0,
    size: tuple[int, int] = VIDEO_SIZE,
    progress: bool = False,
) -> dict:
    """``<scene>_reference.mp4``: the scene's reference clip replayed kinematically on its terrain
    (every ``stride``-th frame, one renderer), the motion a policy for it must learn."""
    import gymnasium as gym

    width, height = size
    env = gym.make(env_id(scene), render_mode="rgb_array", play=True, width=width, height=height)
    base = env.unwrapped
    _fast_rendering(env)
    env.reset(seed=0)
    last = min(base.ref.num_frames, int(max_seconds * base.ref.fps))
    todo = range(0, last, stride)
    frames = []
    with _bar(len(todo), f"{scene} reference", progress) as bar:
        for frame in todo:
            base.set_reference_state(frame)
            frames.append(env.render())
            bar.update()
    env.close()
    video = out_dir / f"{scene}_reference.mp4"
    _write_mp4(video, frames, fps=base.ref.fps / stride)
    return {"reference_video": str(video), "frames": len(frames), "seconds": last / base.ref.fps}


def run(
    out: Path,
    sequence: int = 0,
    scene: str = "CB2",
    *,
    policy: str | os.PathLike | None = DEFAULT_POLICY,
    start_frame: int = DEFAULT_START_FRAME,
    seconds: float = DEFAULT_SECONDS,
    stride: int = VIDEO_STRIDE,
    progress: bool = False,
) -> dict:
    """The four stages of the module docstring; writes ``demo.json`` and returns its contents."""
    os.environ.setdefault("MUJOCO_GL", "egl")

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0, c0 = time.perf_counter(), time.process_time()
    stages: dict[str, dict] = {}

    def lap(stage: str) -> None:
        nonlocal t0, c0
        t, c = time.perf_counter(), time.process_time()
        stages[stage] = {"wall_s": round(t - t0, 1), "cpu_s": round(c - c0, 1)}
        t0, c0 = t, c

    _say("1/4 fetching the pinned assets (G1 model, climbing mocap; cached after the first run)")
    summary: dict = {"assets": {k: str(v) for k, v in assets.fetch_all().items()}}
    lap("assets")
    _say(f"2/4 picturing real climbing sequence {sequence} and the G1 -> climb_and_g1.png")
    summary.update(picture_climb_and_g1(sequence, out / "climb_and_g1.png"))
    lap("picture")
    if policy is not None and Path(policy).is_dir():
        _say(
            f"3/4 rolling out the trained policy {Path(policy).name} from frame {start_frame} for "
            f"{seconds:g} s, the reference as a ghost"
        )
        summary["policy_rollout"] = r = policy_rollout(
            policy,
            out,
            start_frame=start_frame,
            seconds=seconds,
            stride=stride,
            progress=progress,
        )
        state = f"fell at {r['seconds']} s" if r["fell"] else f"up for {r['seconds']} s"
        _say(f"    {state} (frames {r['start_frame']}-{r['end_frame']}) -> {r['policy_video']}")
    else:
        summary["policy_rollout"] = f"skipped: no policy bundle at {policy}"
        _say(f"3/4 skipped: no policy bundle at {policy}")
    lap("policy_rollout")
    try:
        from meshmimic_envs.scenes import load_scene

        load_scene(scene)
    except Exception as exc:  # scene not built yet, or env package absent
        summary["reference"] = f"skipped: {type(exc).__name__}: {exc}"
        _say(f"4/4 skipped the {scene} reference video: {exc}")
    else:
        _say(f"4/4 replaying the {scene} reference clip on its terrain -> {scene}_reference.mp4")
        summary["reference"] = reference_video(scene, out, stride=stride, progress=progress)
    lap("reference")
    summary["stages"] = stages
    summary["seconds"] = round(sum(v["wall_s"] for v in stages.values()), 1)
    summary["cpu_seconds"] = round(sum(v["cpu_s"] for v in stages.values()), 1)

    write_json_atomic(out / "demo.json", summary)
    _say(f"done in {summary['seconds']} s ({summary['cpu_seconds']} s of CPU): {out}/")
    return summary


def _main(args) -> int:

    summary = run(
        Path(args.out),
        args.sequence,
        args.scene,
        policy=args.policy,
        start_frame=args.start_frame,
        seconds=args.seconds,
        stride=args.stride,
        progress=resolve(args.progress),
    )
    print(json.dumps(summary, indent=2))
    return 0


def register(sub) -> None:

    p = sub.add_parser(
        "demo",
        help="roll out the trained Walk1 policy with its reference ghost; picture a climb; mp4s",
    )
    p.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    p.add_argument(
        "--sequence",
        type=number(int, low=0, high=4),
        default=0,
        help="climbing sequence to picture (0-4)",
    )
    p.add_argument(
        "--scene", default="CB2", help="terrain scene whose reference clip is replayed (CB2)"
    )
    p.add_argument(
        "--policy",
        default=str(DEFAULT_POLICY),
        help="policy bundle to roll out (default: the committed Walk1 bundle)",
    )
    p.add_argument(
        "--start-frame",
        type=int,
        default=DEFAULT_START_FRAME,
        help=f"reference frame the rollout starts from (default {DEFAULT_START_FRAME})",
    )
    p.add_argument(
        "--seconds",
        type=float,
        default=DEFAULT_SECONDS,
        help=f"rollout length, s (default {DEFAULT_SECONDS:g}: the whole Walk1 clip)",
    )
    p.add_argument(
        "--stride",
        type=int,
        default=VIDEO_STRIDE,
        help=f"render every N-th step (default {VIDEO_STRIDE}: {50 / VIDEO_STRIDE:.3g} fps)",
    )
    add_progress_flag(p)
    p.set_defaults(func=_main)
