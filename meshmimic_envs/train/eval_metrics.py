"""The evaluation's figures: per-step tracking errors and reward, the summary of episode rows,
its markdown table, the clip's sha256. Moved out of ``train/evaluate.py`` (issue 22), which
re-exports them."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from meshmimic_envs.errors import MeshMimicError

METRICS = (
    "success_rate",
    "mpkpe_mm",
    "torso_pos_error_mm",
    "ee_pos_error_mm",
    "episode_length",
    "return",
)


def tracking_reward(info: dict) -> float:
    """The sum of the weighted ``*_error_exp`` tracking terms of a step's ``info`` (0 if none)."""
    return float(
        sum(v for k, v in info.items() if k.startswith("reward_") and k.endswith("_error_exp"))
    )


def tracking_errors_m(env: gym.Env) -> dict[str, float]:
    """World-frame position errors of the step (m): mean over bodies, anchor, end effectors."""
    u = env.unwrapped
    try:
        body, ref = np.asarray(u.body_pos_w), np.asarray(u.ref_body_pos_w)  # (B, 3) m
        anchor, ee = u.anchor, np.asarray(u.ee_index)
    except AttributeError as exc:
        raise MeshMimicError(
            f"{type(u).__name__} lacks the tracked-body arrays the evaluation reads "
            f"(body_pos_w, ref_body_pos_w, anchor, ee_index): {exc}"
        ) from exc
    d = np.linalg.norm(ref - body, axis=-1)  # (B,)
    return {"mpkpe": float(d.mean()), "torso_pos": float(d[anchor]), "ee_pos": float(d[ee].mean())}


class TrackingErrorsWrapper(gym.Wrapper):
    """Adds ``info["eval_<error>_m"]`` after each step, before a VecEnv resets the env."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info.update({f"eval_{k}_m": v for k, v in tracking_errors_m(self.env).items()})
        return obs, reward, terminated, truncated, info


def summarize(rows: list[dict[str, float]]) -> dict[str, Any]:
    """Means over episodes (``success_rate`` from the per-episode ``success``); with start frames
    recorded, ``frame0`` (the episodes from frame 0: success, length, the frame it fell at) and
    ``random_starts`` (the others: success rate, mean and median length) as well."""
    out: dict[str, Any] = {
        "episodes": len(rows),
        "success_rate": float(np.mean([r["success"] for r in rows])),
    }
    for k in (*METRICS[1:], "tracking_reward"):
        out[k] = float(np.mean([r[k] for r in rows]))
    out["episode_tracking_reward"] = float(
        np.mean([r["tracking_reward"] * r["episode_length"] for r in rows])
    )
    if rows and "start_frame" in rows[0]:
        zero = [r for r in rows if r["start_frame"] == 0 and not r.get("random_start")]
        others = [r for r in rows if r.get("random_start")]
        if zero:
            falls = [r["fall_frame"] for r in zero if r["fall_frame"] is not None]
            out["frame0"] = {
                "episodes": len(zero),
                "success_rate": float(np.mean([r["success"] for r in zero])),
                "episode_length": float(np.mean([r["episode_length"] for r in zero])),
                "fall_frame": int(np.median(falls)) if falls else None,
                "mpkpe_mm": float(np.mean([r["mpkpe_mm"] for r in zero])),
            }
        if others:
            lengths = [r["episode_length"] for r in others]
            out["random_starts"] = {
                "episodes": len(others),
                "start_frames": sorted({r["start_frame"] for r in others}),
                "success_rate": float(np.mean([r["success"] for r in others])),
                "episode_length": float(np.mean(lengths)),
                "median_episode_length": float(np.median(lengths)),
                "mpkpe_mm": float(np.mean([r["mpkpe_mm"] for r in others])),
            }
    return out


def markdown_table(summary: dict[str, Any], title: str = "") -> str:
    """A one-row markdown table of the summary metrics (with the frame-0 and random-start columns
    when the summary has them)."""
    cols = [k for k in METRICS]
    cells = [f"{summary[k]:.3g}" for k in METRICS]
    f0, rs = summary.get("frame0"), summary.get("random_starts")
    if f0:
        cols += ["frame 0: success", "frame 0: fell at"]
        cells += [
            f"{f0['success_rate']:.3g}",
            "-" if f0["fall_frame"] is None else str(f0["fall_frame"]),
        ]
    if rs:
        cols += [f"{rs['episodes']} random starts: success", "median length"]
        cells += [f"{rs['success_rate']:.3g}", f"{rs['median_episode_length']:.3g}"]
    head = "| " + " | ".join(["run", *cols]) + " |"
    sep = "|" + "---|" * (len(cols) + 1)
    row = "| " + " | ".join([title, *cells]) + " |"
    return "\n".join([head, sep, row]) + "\n"


def clip_sha256(scene_cfg) -> str | None:
    """sha256 of the ``clip.npz`` an env config reads (``scene_dir`` or ``datasets/<scene>``);
    None when it cannot be found (a synthetic test scene)."""
    import hashlib

    try:
        if getattr(scene_cfg, "scene_dir", None):
            folder = Path(scene_cfg.scene_dir)
        else:
            from meshmimic_envs.scenes.scene import scene_folder

            folder = Path(scene_folder(scene_cfg.scene))
        return hashlib.sha256((folder / "clip.npz").read_bytes()).hexdigest()
    except (MeshMimicError, OSError, TypeError, AttributeError):
        return None
