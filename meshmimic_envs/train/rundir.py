"""A run dir's files: ``config.json`` (the run record), ``model.zip`` + ``vecnormalize.pkl``,
``checkpoints/`` and what ``--resume`` reads from them. Moved out of ``train/train.py`` (issue 22);
``train.train`` re-exports it."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.train.config import TrainCfg, train_cfg_from_dict


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON atomically (temp file, then ``os.replace``)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str) + "\n")
    os.replace(tmp, path)


def save_run(model, venv, run_dir: Path) -> None:
    """``model.zip`` and ``vecnormalize.pkl``, each written to a temp path first."""
    tmp = run_dir / "model.tmp.zip"
    model.save(str(tmp))
    os.replace(tmp, run_dir / "model.zip")
    tmp = run_dir / "vecnormalize.tmp.pkl"
    venv.save(str(tmp))
    os.replace(tmp, run_dir / "vecnormalize.pkl")


CHECKPOINT_PREFIX = "model"


def last_checkpoint(run_dir: str | os.PathLike) -> tuple[Path, Path | None, int] | None:
    """The newest ``checkpoints/model_<N>_steps.zip`` of a run with its VecNormalize statistics
    (``model_vecnormalize_<N>_steps.pkl``, None if absent) and N; None if the run has none."""
    import re

    folder = Path(run_dir) / "checkpoints"
    found = []
    for path in folder.glob(f"{CHECKPOINT_PREFIX}_*_steps.zip") if folder.is_dir() else ():
        m = re.fullmatch(rf"{CHECKPOINT_PREFIX}_(\d+)_steps\.zip", path.name)
        if m:
            found.append((int(m[1]), path))
    if not found:
        return None
    steps, path = max(found)
    stats = folder / f"{CHECKPOINT_PREFIX}_vecnormalize_{steps}_steps.pkl"
    return path, (stats if stats.is_file() else None), steps


def save_checkpoint(model, venv, run_dir: Path) -> Path:
    """``checkpoints/model_<N>_steps.zip`` and its VecNormalize statistics now (N: the model's
    sample count), named as SB3's CheckpointCallback names them."""
    folder = run_dir / "checkpoints"
    folder.mkdir(parents=True, exist_ok=True)
    n = int(model.num_timesteps)
    path = folder / f"{CHECKPOINT_PREFIX}_{n}_steps.zip"
    tmp = folder / f".{CHECKPOINT_PREFIX}_{n}_steps.tmp.zip"
    model.save(str(tmp))
    os.replace(tmp, path)
    tmp = folder / f".{CHECKPOINT_PREFIX}_vecnormalize_{n}_steps.tmp.pkl"
    venv.save(str(tmp))
    os.replace(tmp, folder / f"{CHECKPOINT_PREFIX}_vecnormalize_{n}_steps.pkl")
    return path


def read_run_record(run_dir: str | os.PathLike) -> dict:
    """``<run_dir>/config.json`` as a dict, or :class:`InvalidConfig` naming what is wrong."""
    path = Path(run_dir) / "config.json"
    if not Path(run_dir).is_dir():
        raise InvalidConfig(f"{run_dir}: not a run directory (no such folder)")
    if not path.is_file():
        raise InvalidConfig(f"{path}: no config.json (is {run_dir} a `meshmimic train` run dir?)")
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InvalidConfig(f"{path}: not readable JSON: {exc}") from exc
    if not isinstance(record, dict) or not isinstance(record.get("train"), dict):
        raise InvalidConfig(f"{path}: expected a JSON object with a 'train' object")
    return record


def resume_cfg(run_dir: str | os.PathLike) -> tuple[TrainCfg, Path, Path | None, int]:
    """The config of a run to resume, its newest checkpoint, the checkpoint's VecNormalize
    statistics and its sample count.

    Raises:
        InvalidConfig: not a run dir, a run that has finished, or one without a checkpoint.
    """

    record = read_run_record(run_dir)
    cfg = train_cfg_from_dict(record["train"], where=str(Path(run_dir) / "config.json"))
    cfg.out = str(run_dir)
    if record.get("status") == "trained":
        raise InvalidConfig(f"--resume {run_dir}: the run has finished (status 'trained')")
    found = last_checkpoint(run_dir)
    if found is None:
        raise InvalidConfig(
            f"--resume {run_dir}: no checkpoint in {Path(run_dir) / 'checkpoints'} to resume from"
        )
    return (cfg, *found)
