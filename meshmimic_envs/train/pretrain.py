"""Pre-train then fine-tune (the paper's recipe): a generic tracker on all clips, then one policy
per scene.

1. ``generic/``: :func:`~meshmimic_envs.train.train.train` on all ``scenes`` at once; every env
   samples a scene per episode (:class:`~meshmimic_envs.train.multiclip.MultiClipEnv`).
2. ``finetune/<Scene>/``: for each scene, a run on that scene alone that starts from the generic
   run's weights and observation statistics (``init=generic``).
3. ``summary.json`` / ``summary.md``: per scene, the evaluation of the generic tracker and of the
   fine-tuned policy (same metrics as ``meshmimic eval``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from meshmimic_envs.atomic import write_text_atomic
from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.train.config import PretrainCfg, cfg_to_dict
from meshmimic_envs.train.evaluate import METRICS, evaluate
from meshmimic_envs.train.train import train, write_json


def pretrain(cfg: PretrainCfg) -> dict[str, Any]:
    """Run the generic tracker and the per-scene fine-tunes of ``cfg``; returns the summary."""

    if not cfg.scenes:
        raise InvalidConfig("PretrainCfg.scenes is empty")
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "config.json", {"pretrain": cfg_to_dict(cfg)})
    episodes = max(cfg.base.eval_episodes, 1)
    generic_cfg = dataclasses.replace(
        cfg.base,
        scenes=tuple(cfg.scenes),
        env_id=None,
        init=None,
        timesteps=cfg.generic_timesteps,
        out=str(out / "generic"),
        eval_episodes=0,
    )
    generic = train(generic_cfg)
    summary: dict[str, Any] = {"generic": str(generic), "scenes": {}}
    for scene in cfg.scenes:
        generic_eval = evaluate(
            generic, episodes=episodes, scene=scene, out=out / "generic" / f"eval_{scene}"
        )
        tuned = train(
            dataclasses.replace(
                cfg.base,
                scenes=(scene,),
                env_id=None,
                init=str(generic),
                timesteps=cfg.finetune_timesteps,
                out=str(out / "finetune" / scene),
            )
        )
        tuned_eval = (
            _read_eval(tuned) if cfg.base.eval_episodes else evaluate(tuned, episodes=episodes)
        )
        summary["scenes"][scene] = {
            "generic": _metrics(generic_eval),
            "finetuned": _metrics(tuned_eval),
            "finetune_dir": str(tuned),
        }
        write_json(out / "summary.json", summary)
    md = out / "summary.md"
    write_text_atomic(md, summary_table(summary))
    return summary


def _read_eval(run: Path) -> dict[str, Any]:
    import json

    return json.loads((run / "eval.json").read_text())


def _metrics(result: dict[str, Any]) -> dict[str, float]:
    return {k: result[k] for k in METRICS}


def summary_table(summary: dict[str, Any]) -> str:
    """Markdown: one row per (scene, generic | fine-tuned)."""
    lines = ["| scene | policy | " + " | ".join(METRICS) + " |", "|" + "---|" * (len(METRICS) + 2)]
    for scene, rows in summary["scenes"].items():
        for which in ("generic", "finetuned"):
            vals = " | ".join(f"{rows[which][k]:.3g}" for k in METRICS)
            lines.append(f"| {scene} | {which} | {vals} |")
    return "\n".join(lines) + "\n"
