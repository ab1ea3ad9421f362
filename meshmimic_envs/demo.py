"""``meshmimic demo``: the main job a new user runs first.

1. fetches the third-party assets (G1 model, real climbing mocap) into the cache;
2. loads a real climbing sequence with its boxes and the G1, and writes a picture of both;
3. when the scene is built (``datasets/<Scene>/``), rolls out ``MeshMimic-<Scene>-v0`` and writes an
   mp4 of the robot tracking its reference clip, plus a plot of the per-step tracking reward.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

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

    from meshmimic_envs.assets import climb_box_files
    from meshmimic_envs.human import load_climb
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


def rollout_video(scene: str, out_dir: Path, *, stride: int = 2, max_seconds: float = 8.0) -> dict:
    """Two videos of ``MeshMimic-<scene>-v0`` and a reward plot.

    ``<scene>_reference.mp4``: the reference clip replayed kinematically on its terrain (what the
    policy must learn); ``<scene>_rollout.mp4``: a physics rollout (play mode) of a PD policy that
    targets the reference joint angles, with the reference as a translucent ghost. Without a trained
    policy that rollout falls within a second or two: tracking needs a policy (``meshmimic train``).
    """
    import gymnasium as gym
    import imageio.v2 as imageio
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import meshmimic_envs  # noqa: F401  (registers the envs)
    from meshmimic_envs.envs.registration import env_id
    from meshmimic_envs.robots import g1

    env = gym.make(env_id(scene), render_mode="rgb_array", play=True, width=400, height=300)
    base = env.unwrapped
    out_dir.mkdir(parents=True, exist_ok=True)
    env.reset(seed=0)
    last = min(base.ref.num_frames, int(max_seconds * base.ref.fps))
    frames = []
    for frame in range(0, last, stride):
        base.set_reference_state(frame)
        frames.append(env.render())
    reference = out_dir / f"{scene}_reference.mp4"
    imageio.mimsave(reference, frames, fps=base.ref.fps / stride)

    env.reset(seed=0, options={"frame": 0})
    frames, rewards, terms = [env.render()], [], {}
    for step in range(last):
        ref_joint_pos = base.ref.qpos[min(base.frame, base.ref.num_frames - 1), 7:]
        action = (ref_joint_pos - g1.DEFAULT_JOINT_POS) / g1.ACTION_SCALE
        _, reward, terminated, truncated, info = env.step(action.astype(np.float32))
        rewards.append(reward)
        for k, v in info.items():
            if k.startswith("reward_"):
                terms.setdefault(k[7:], []).append(v)
        if step % stride == 0:
            frames.append(env.render())
        if terminated or truncated:
            break
    env.close()
    rollout = out_dir / f"{scene}_rollout.mp4"
    imageio.mimsave(rollout, frames, fps=50 / stride)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    t = np.arange(len(rewards)) / 50.0
    ax.plot(t, rewards, color="k", lw=2, label="total")
    for k, v in terms.items():
        ax.plot(t, v, lw=0.8, label=k)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("reward per step")
    ax.set_title(f"{env_id(scene)}: PD on reference joints (no policy), play mode")
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(out_dir / f"{scene}_reward.png", dpi=110)
    plt.close(fig)
    return {
        "reference_video": str(reference),
        "rollout_video": str(rollout),
        "rollout_steps": len(rewards),
        "terminated": bool(terminated),
        "mean_reward": float(np.mean(rewards)),
    }


def run(out: Path, sequence: int = 0, scene: str = "CB2") -> dict:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from meshmimic_envs import assets

    summary = {"assets": {k: str(v) for k, v in assets.fetch_all().items()}}
    summary.update(picture_climb_and_g1(sequence, out / "climb_and_g1.png"))
    try:
        from meshmimic_envs.scenes import load_scene

        load_scene(scene)
    except Exception as exc:  # scene not built yet, or env package absent
        summary["rollout"] = f"skipped: {type(exc).__name__}: {exc}"
    else:
        summary["rollout"] = rollout_video(scene, out)
    (out / "demo.json").write_text(json.dumps(summary, indent=2))
    return summary


def _main(args) -> int:
    print(json.dumps(run(Path(args.out), args.sequence, args.scene), indent=2))
    return 0


def register(sub) -> None:
    p = sub.add_parser(
        "demo", help="fetch assets, picture real mocap + G1, roll out a scene's env to mp4"
    )
    p.add_argument("--out", default="out/demo", help="output folder")
    p.add_argument("--sequence", type=int, default=0, help="climbing sequence to picture (0-4)")
    p.add_argument("--scene", default="CB2", help="scene to roll out when built")
    p.set_defaults(func=_main)
