"""Kinematic replay of a scene's reference in the mjlab scene: the contacts between the robot and the
terrain at every frame, as MuJoCo Warp detects them.

``python -m meshmimic_mjlab.replay --scene-dir DIR --out contacts.json`` builds the task's env (one
world, CPU), writes each frame's pelvis pose and joint angles into the simulation (zero velocity),
runs ``forward`` and records, per frame and robot collision geom, the lowest contact point's height
(m) and the distance (m, negative: penetration) against any terrain geom (floor included). The
MeshMimic side writes the same file from ``MeshMimic-<Scene>-v0`` (``meshmimic_envs.export.mjlab.
reference_contact_heights``) so the two stacks' contacts can be compared.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def contact_heights(
    scene_dir: str | None = None, *, margin: float = 0.0, device: str = "cpu"
) -> dict:
    """``{"stack", "scene", "frames", "contacts": [[frame, robot_geom, z, dist], ...],
    "max_contacts": ...}`` for the reference of ``scene_dir`` (default
    ``$MESHMIMIC_MJLAB_SCENE``). ``margin`` (m) is set on the terrain geoms so that contacts up to
    that far apart count too (feet just above the floor)."""
    import torch
    from mjlab.envs import ManagerBasedRlEnv

    from meshmimic_mjlab.env_cfgs import meshmimic_g1_tracking_env_cfg

    cfg = meshmimic_g1_tracking_env_cfg(play=True, scene_dir=scene_dir)
    cfg.scene.num_envs = 1
    cfg.events = {}  # no randomisation: the geometry as exported
    env = ManagerBasedRlEnv(cfg=cfg, device=device)
    try:
        robot = env.scene["robot"]
        m = env.sim.mj_model
        names = [m.geom(i).name for i in range(m.ngeom)]
        robot_geom = {
            i: n.removeprefix("robot/") for i, n in enumerate(names) if n.startswith("robot/")
        }
        terrain_geom = {i for i, n in enumerate(names) if m.geom_bodyid[i] == 0 or n == "floor"}
        terrain_geom |= {i for i, n in enumerate(names) if n.startswith("meshmimic_")}
        if margin:
            ids_t = torch.tensor(sorted(terrain_geom), device=device)
            env.sim.model.geom_margin[:, ids_t] = margin
        with np.load(cfg.commands["motion"].motion_file) as z:
            joint_pos = torch.tensor(z["joint_pos"], dtype=torch.float32, device=device)
            root_pos = torch.tensor(z["body_pos_w"][:, 0], dtype=torch.float32, device=device)
            root_quat = torch.tensor(z["body_quat_w"][:, 0], dtype=torch.float32, device=device)
        ids = torch.tensor([0], device=device)
        zeros6 = torch.zeros(1, 6, device=device)
        contacts, most = [], 0
        wd = env.sim.wp_data
        for t in range(joint_pos.shape[0]):
            root = torch.cat([root_pos[t : t + 1], root_quat[t : t + 1], zeros6], dim=1)
            robot.write_root_state_to_sim(root, env_ids=ids)
            robot.write_joint_state_to_sim(
                joint_pos[t : t + 1], torch.zeros_like(joint_pos[t : t + 1]), env_ids=ids
            )
            env.sim.forward()
            n = int(wd.nacon.numpy()[0])
            most = max(most, n)
            geom = wd.contact.geom.numpy()[:n]
            pos = wd.contact.pos.numpy()[:n]
            dist = wd.contact.dist.numpy()[:n]
            best: dict[str, tuple[float, float]] = {}
            for (g0, g1), p, d in zip(geom, pos, dist):
                if g0 in robot_geom and g1 in terrain_geom:
                    r = robot_geom[g0]
                elif g1 in robot_geom and g0 in terrain_geom:
                    r = robot_geom[g1]
                else:
                    continue
                if r not in best or p[2] < best[r][0]:
                    best[r] = (float(p[2]), float(d))
            contacts += [[t, r, z, d] for r, (z, d) in sorted(best.items())]
        return {
            "stack": "mjlab",
            "scene": Path(cfg.scene_dir).name,
            "frames": int(joint_pos.shape[0]),
            "contacts": contacts,
            "max_contacts": most,
            "margin": margin,
        }
    finally:
        env.close()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m meshmimic_mjlab.replay", description=__doc__)
    p.add_argument(
        "--scene-dir", default=None, help="scene folder (default $MESHMIMIC_MJLAB_SCENE)"
    )
    p.add_argument("--out", required=True, help="JSON file to write")
    p.add_argument(
        "--margin", type=float, default=0.0, help="contact margin on the terrain geoms, m (0)"
    )
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    result = contact_heights(args.scene_dir, margin=args.margin)
    result["seconds"] = round(time.perf_counter() - t0, 1)
    Path(args.out).write_text(json.dumps(result) + "\n")
    print(
        f"mjlab replay: {result['frames']} frames, {len(result['contacts'])} robot-terrain geom "
        f"contacts, at most {result['max_contacts']} contacts a frame -> {args.out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
