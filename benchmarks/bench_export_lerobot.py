"""Write and open a rollout-sized LeRobot v3.0 dataset: our pyarrow code vs the official one.

    python benchmarks/bench_export_lerobot.py [--episodes 10 --frames 500]
    ~/.cache/meshmimic/lerobot-venv/bin/python benchmarks/bench_export_lerobot.py  # with the peer

The peer (lerobot-dataset 0.4.4: ``LeRobotDataset.create``, ``add_frame``, ``save_episode``) runs
where it is installed (``scripts/check_lerobot_official.sh`` makes that venv). Same data for both:
per frame a 100-d policy observation, a 150-d critic observation, 29-d action and raw action, a
reward and 3 flags, like the MeshMimic rollouts. Prints medians of ``--repeats`` runs and ratios.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from meshmimic_envs.envs.registration import env_id as scene_env_id  # noqa: E402
from meshmimic_envs.export import EpisodeData, Feature, export_lerobot, load_lerobot  # noqa: E402

FEATURES = {
    "observation.state": Feature(dtype="float32", shape=(100,)),
    "observation.critic": Feature(dtype="float32", shape=(150,)),
    "action": Feature(dtype="float32", shape=(29,)),
    "action.raw": Feature(dtype="float32", shape=(29,)),
    "next.reward": Feature(dtype="float32", shape=(1,)),
    "next.done": Feature(dtype="bool", shape=(1,)),
    "next.terminated": Feature(dtype="bool", shape=(1,)),
    "next.truncated": Feature(dtype="bool", shape=(1,)),
}


def make_episodes(n: int, t_len: int) -> list[EpisodeData]:
    rng = np.random.default_rng(0)
    episodes = []
    for i in range(n):
        frames = {
            k: (
                rng.normal(size=(t_len, *f.shape)).astype(np.float32)
                if f.dtype == "float32"
                else np.zeros((t_len, 1), dtype=bool)
            )
            for k, f in FEATURES.items()
        }
        frames["next.done"][-1] = True
        episodes.append(EpisodeData(task=f"task {i % 2}", frames=frames))
    return episodes


def ours_write(root: Path, episodes) -> None:
    export_lerobot(root, episodes, features=FEATURES, fps=50)


def peer_write(root: Path, episodes, lerobot_dataset) -> None:
    features = {k: {"dtype": f.dtype, "shape": f.shape, "names": None} for k, f in FEATURES.items()}
    ds = lerobot_dataset.create(
        "bench/peer", fps=50, features=features, root=root, use_videos=False
    )
    for ep in episodes:
        for t in range(ep.num_frames):
            ds.add_frame({**{k: v[t] for k, v in ep.frames.items()}, "task": ep.task})
        ds.save_episode()
    ds.finalize()


def flat_scene_env_id(work: Path) -> str:
    """Register a flat-ground scene (a walking clip of the default stance) and return its env id."""
    from meshmimic_envs.clips.kinematics import clip_from_qpos
    from meshmimic_envs.envs.registration import register_scene
    from meshmimic_envs.robots import g1
    from meshmimic_envs.scenes.scene import Scene, save_scene
    from meshmimic_envs.terrain import Terrain

    qpos = np.tile(g1.default_qpos(), (500, 1))
    qpos[:, 0] = 0.5 * np.arange(500) / 50
    clip = clip_from_qpos(qpos, 50, terrain_id="flat", source="benchmark")
    folder = save_scene(
        Scene(name="BenchFlat", terrain=Terrain(name="flat"), clip=clip), work / "BenchFlat"
    )
    return register_scene(scene_dir=folder, name="BenchFlat")[0]


def rollout_overhead(env_id: str, episodes: int, steps: int, work: Path) -> list[tuple[str, float]]:
    """Plain ``env.step`` loop vs :func:`export_rollouts` on the same env, seeds and zero policy."""
    import gymnasium as gym

    from meshmimic_envs.export import export_rollouts

    env = gym.make(env_id)

    def plain():
        for ep in range(episodes):
            env.reset(seed=ep)
            for _ in range(steps):
                _, _, term, trunc, _ = env.step(np.zeros(env.action_space.shape, np.float32))
                if term or trunc:
                    break

    def export():
        export_rollouts(
            env,
            episodes,
            work / f"roll-{time.perf_counter_ns()}",
            max_steps=steps,
            policy="zero",  # the same steps as the loop above
            start_frames="env",
        )

    t_plain = timed(plain, 1)
    t_export = timed(export, 1)
    env.close()
    return [("env.step loop alone", t_plain), ("export_rollouts (same steps, + write)", t_export)]


def timed(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--frames", type=int, default=500, help="frames per episode")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--rollouts",
        action="store_true",
        help="also time export_rollouts against a plain env.step loop (MeshMimic env)",
    )
    parser.add_argument("--scene", help="scene for --rollouts (default: a flat scene made here)")
    args = parser.parse_args()
    try:
        from ledataset.datasets.lerobot_dataset import LeRobotDataset
    except ImportError:
        try:
            from lerobot.datasets.lerobot_dataset import LeRobotDataset
        except ImportError:
            LeRobotDataset = None
    episodes = make_episodes(args.episodes, args.frames)
    total = args.episodes * args.frames
    work = Path(tempfile.mkdtemp(prefix="bench-lerobot-"))
    os.environ.setdefault("HF_HOME", str(work / "hf"))
    rows = []
    try:
        counter = iter(range(10**6))

        def fresh(name):
            return work / f"{name}-{next(counter)}"

        w_ours = timed(lambda: ours_write(fresh("ours"), episodes), args.repeats)
        ours_root = fresh("ours")
        ours_write(ours_root, episodes)
        r_ours = timed(lambda: load_lerobot(ours_root), args.repeats)
        rows.append(("write, ours (pyarrow)", w_ours))
        rows.append(("open, ours (load_lerobot)", r_ours))
        if LeRobotDataset is not None:
            w_peer = timed(
                lambda: peer_write(fresh("peer"), episodes, LeRobotDataset), args.repeats
            )
            r_peer = timed(lambda: LeRobotDataset("bench/ours", root=ours_root), args.repeats)
            rows.append(("write, official create/add_frame/save_episode", w_peer))
            rows.append(("open our files, official LeRobotDataset", r_peer))
        if args.rollouts:
            env_id = scene_env_id(args.scene) if args.scene else flat_scene_env_id(work)
            steps = min(args.frames, 200)
            roll = rollout_overhead(env_id, 2, steps, work)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(
        f"{args.episodes} episodes x {args.frames} frames = {total} frames, "
        f"median of {args.repeats}"
    )
    for name, sec in rows:
        print(f"  {name:48s} {sec * 1e3:9.1f} ms  {total / sec:12.0f} frames/s")
    if LeRobotDataset is not None:
        print(
            f"  write speed-up, ours vs official: {w_peer / w_ours:.1f}x; "
            f"open: {r_peer / r_ours:.1f}x"
        )
    else:
        print("  (official loader not installed: peer rows skipped)")
    if args.rollouts:
        print(f"rollouts of {env_id}, 2 episodes, zero action, at most {steps} steps each:")
        for name, sec in roll:
            print(f"  {name:48s} {sec * 1e3:9.1f} ms")
        print(f"  recording + writing overhead: {roll[1][1] / roll[0][1] - 1:+.1%}")


if __name__ == "__main__":
    main()
