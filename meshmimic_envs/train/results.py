"""Benchmark results as a documented, versioned JSON file that anyone can add rows to.

``meshmimic bench`` measures trials (scene x algorithm x seed at one sample budget); this module
turns them into rows of a results file, validates such files on load and draws the leaderboard
(mean and spread over seeds per scene, env variant and algorithm). A user who benchmarks another
algorithm appends rows with the same fields (by hand or with :func:`append_rows`) and the table
shows them beside ours. The format (``docs/benchmarks.md``, "Trained policies and benchmark
results"):

.. code-block:: json

    {"schema": "meshmimic-bench-results", "schema_version": 1,
     "rows": [{"scene": "Walk1", "env_id": "MeshMimic-Walk1-v0", "algo": "ppo", "seed": 0,
               "samples": 20000, "success_frame0": 0.0, "episode_length_frame0": 38,
               "success_random_starts": 0.1, "episode_length_random_starts": 31.5,
               "random_starts": 10, "tracking_reward": 2.6, "mpkpe_mm": 95.0,
               "samples_per_s": 210.0, "wall_s": 95.0, "settings": "...",
               "hardware": "...", "command": "meshmimic bench ...",
               "source": "meshmimic bench", "clip_sha256": "..."}]}

Every row is one trained policy evaluated in play mode with its deterministic actions (the
evaluation of ``meshmimic eval``: from frame 0 over the whole clip, and from ``random_starts``
seeded random start frames). :data:`ROW_FIELDS` documents each field, its type and whether it is
required.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from meshmimic_envs.atomic import write_json_atomic
from meshmimic_envs.envs.registration import env_id as env_id_for
from meshmimic_envs.errors import MeshMimicError

SCHEMA = "meshmimic-bench-results"
SCHEMA_VERSION = 1
READABLE_VERSIONS = (1,)


class InvalidResults(MeshMimicError):
    """A benchmark results file that does not follow the schema (the message names the file, the
    row and the field)."""


# name -> (types, required, doc)
ROW_FIELDS: dict[str, tuple[tuple[type, ...], bool, str]] = {
    "scene": ((str,), True, "scene name (datasets/<Scene>/)"),
    "env_id": ((str,), True, "Gymnasium id trained and evaluated on (its -NoStateEst or not)"),
    "algo": ((str,), True, "algorithm name (free text: ppo, sac, or yours)"),
    "seed": ((int,), True, "training seed"),
    "samples": ((int,), True, "training budget, control steps (50 per simulated second)"),
    "success_frame0": (
        (float, int),
        True,
        "1 if the deterministic policy in play mode tracks the whole clip from frame 0, else 0",
    ),
    "episode_length_frame0": ((float, int), True, "control steps survived from frame 0"),
    "success_random_starts": (
        (float, int, type(None)),
        False,
        "fraction of the random start frames from which it reaches the clip's end",
    ),
    "episode_length_random_starts": (
        (float, int, type(None)),
        False,
        "mean control steps survived from the random start frames",
    ),
    "random_starts": ((int,), False, "number of random start frames (seeded, seed 0)"),
    "tracking_reward": (
        (float, int, type(None)),
        False,
        "mean per step of the weighted *_error_exp reward terms over the eval episodes (0-5)",
    ),
    "mpkpe_mm": ((float, int, type(None)), False, "mean per-keypoint position error, world, mm"),
    "final_train_return": (
        (float, int, type(None)),
        False,
        "mean return of the last 10 % of training episodes",
    ),
    "final_train_episode_length": (
        (float, int, type(None)),
        False,
        "mean length of the last 10 % of training episodes (control steps)",
    ),
    "samples_per_s": ((float, int, type(None)), False, "training throughput, samples/s"),
    "wall_s": ((float, int, type(None)), False, "training wall time, s"),
    "settings": ((str,), False, "what differs from the defaults (networks, update ratio, ...)"),
    "hardware": ((str,), False, "where it ran (CPU, cores, load)"),
    "command": ((str,), False, "the command that trained it"),
    "source": ((str,), False, "who measured it (meshmimic bench, a user's name or paper)"),
    "clip_sha256": ((str, type(None)), False, "sha256 of the clip.npz evaluated on"),
    "run": ((str, type(None)), False, "run directory (not portable; for the record)"),
}
REQUIRED = tuple(k for k, (_, req, _) in ROW_FIELDS.items() if req)


def check_row(row: Any, where: str) -> dict[str, Any]:
    """``row`` if it follows :data:`ROW_FIELDS`, else :class:`InvalidResults` naming the field."""
    if not isinstance(row, dict):
        raise InvalidResults(f"{where}: a row must be a JSON object, got {type(row).__name__}")
    unknown = sorted(set(row) - set(ROW_FIELDS))
    if unknown:
        raise InvalidResults(
            f"{where}: unknown field {unknown[0]!r}; valid fields: {', '.join(ROW_FIELDS)}"
        )
    for name in REQUIRED:
        if name not in row:
            raise InvalidResults(f"{where}: missing required field {name!r}")
    for name, value in row.items():
        types, _, _ = ROW_FIELDS[name]
        if isinstance(value, bool) or not isinstance(value, types):
            names = "/".join("null" if t is type(None) else t.__name__ for t in types)
            raise InvalidResults(f"{where}: field {name!r} must be {names}, got {value!r}")
        if isinstance(value, float) and not math.isfinite(value):
            raise InvalidResults(f"{where}: field {name!r} must be finite, got {value!r}")
    if row["samples"] < 1:
        raise InvalidResults(f"{where}: field 'samples' must be >= 1, got {row['samples']}")
    for name in ("success_frame0", "success_random_starts"):
        v = row.get(name)
        if v is not None and not 0.0 <= v <= 1.0:
            raise InvalidResults(f"{where}: field {name!r} must be in [0, 1], got {v!r}")
    return row


def load_results(path: str | os.PathLike) -> list[dict[str, Any]]:
    """The rows of a results file, checked (:class:`InvalidResults` on any deviation)."""
    path = Path(path)
    if not path.is_file():
        raise InvalidResults(f"{path}: no such results file")
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InvalidResults(f"{path}: not readable JSON: {exc}") from exc
    if not isinstance(data, dict) or data.get("schema") != SCHEMA:
        raise InvalidResults(f'{path}: expected a JSON object with "schema": "{SCHEMA}"')
    version = data.get("schema_version")
    if version not in READABLE_VERSIONS:
        raise InvalidResults(
            f"{path}: schema_version {version!r}; readable versions: "
            + ", ".join(map(str, READABLE_VERSIONS))
        )
    rows = data.get("rows")
    if not isinstance(rows, list):
        raise InvalidResults(f"{path}: 'rows' must be a list")
    return [check_row(r, f"{path}: rows[{i}]") for i, r in enumerate(rows)]


def write_results(path: str | os.PathLike, rows: list[dict[str, Any]]) -> Path:
    """Write ``rows`` (checked) as a results file, atomically."""
    rows = [check_row(r, f"{path}: rows[{i}]") for i, r in enumerate(rows)]
    return write_json_atomic(
        path, {"schema": SCHEMA, "schema_version": SCHEMA_VERSION, "rows": rows}
    )


def append_rows(path: str | os.PathLike, rows: list[dict[str, Any]]) -> Path:
    """Add ``rows`` to a results file (created if absent); existing rows are checked too."""
    old = load_results(path) if Path(path).is_file() else []
    return write_results(path, old + list(rows))


def _num(value) -> float | None:
    return None if value is None else float(value)


def row_from_trial(
    run_dir: str | os.PathLike,
    evaluation: dict[str, Any],
    *,
    settings: str = "",
    hardware: str = "",
    command: str = "",
    source: str = "meshmimic bench",
) -> dict[str, Any]:
    """A results row of one trained run (``config.json``, ``monitor.csv``) and its
    :func:`~meshmimic_envs.train.evaluate.evaluate` result (with ``random_starts``)."""
    from meshmimic_envs.train.bench import final_stats
    from meshmimic_envs.train.config import load_train_cfg
    from meshmimic_envs.train.curves import read_monitor

    run = Path(run_dir)
    cfg = load_train_cfg(run)
    record = json.loads((run / "config.json").read_text())
    scene = evaluation["scenes"][0] if evaluation.get("scenes") else cfg.scenes[0]
    f0 = evaluation.get("frame0") or {}
    rs = evaluation.get("random_starts") or {}
    final = final_stats(read_monitor(run / "monitor.csv"))
    row = {
        "scene": scene,
        "env_id": cfg.env_id or env_id_for(scene, state_estimation=cfg.state_estimation),
        "algo": cfg.algo,
        "seed": int(cfg.seed),
        "samples": int(record.get("num_timesteps") or cfg.timesteps),
        "success_frame0": float(f0.get("success_rate", evaluation["success_rate"])),
        "episode_length_frame0": float(f0.get("episode_length", evaluation["episode_length"])),
        "success_random_starts": _num(rs.get("success_rate")),
        "episode_length_random_starts": _num(rs.get("episode_length")),
        "random_starts": int(rs.get("episodes", 0)),
        "tracking_reward": _num(evaluation.get("tracking_reward")),
        "mpkpe_mm": _num(evaluation.get("mpkpe_mm")),
        "final_train_return": _finite(final["final_return"]),
        "final_train_episode_length": _finite(final["final_episode_length"]),
        "samples_per_s": _num(record.get("steps_per_s")),
        "wall_s": _num(record.get("wall_s")),
        "settings": settings,
        "hardware": hardware,
        "command": command,
        "source": source,
        "clip_sha256": evaluation.get("clip_sha256"),
        "run": str(run),
    }
    return check_row(row, str(run))


def _finite(x: float) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def _cell(values: list[float | None], fmt: str = ".3g") -> str:
    v = np.asarray([x for x in values if x is not None], dtype=float)
    if v.size == 0:
        return "-"
    if v.size == 1:
        return f"{v[0]:{fmt}}"
    std = v.std()
    if std < 1e-9 * max(1.0, abs(v.mean())):  # equal seeds: no float noise in the table
        std = 0.0
    return f"{v.mean():{fmt}} ± {std:.2g}"


LEADERBOARD_COLUMNS = (
    ("success_frame0", "success from frame 0"),
    ("episode_length_frame0", "steps from frame 0"),
    ("success_random_starts", "success, random starts"),
    ("episode_length_random_starts", "steps, random starts"),
    ("tracking_reward", "tracking reward / step"),
    ("mpkpe_mm", "MPKPE (mm)"),
    ("samples_per_s", "samples/s"),
)


def leaderboard(rows: list[dict[str, Any]]) -> str:
    """Markdown: one line per (scene, env id, algorithm, samples), mean ± std over its seeds, best
    steps-from-random-starts first within a scene."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["scene"], r["env_id"], r["algo"], r["samples"]), []).append(r)

    def rank(item):
        (scene, _, _, _), rs = item
        lengths = [r.get("episode_length_random_starts") or 0.0 for r in rs]
        return (scene, -float(np.mean(lengths)))

    head = ["scene", "env id", "algo", "samples", "seeds", *(c[1] for c in LEADERBOARD_COLUMNS)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (scene, env_id, algo, samples), rs in sorted(groups.items(), key=rank):
        cells = [_cell([r.get(k) for r in rs]) for k, _ in LEADERBOARD_COLUMNS]
        seeds = ",".join(str(r["seed"]) for r in sorted(rs, key=lambda r: r["seed"]))
        lines.append(
            f"| {scene} | {env_id} | {algo} | {samples:,} | {seeds} | " + " | ".join(cells) + " |"
        )
    return "\n".join(lines) + "\n"


__all__ = [
    "InvalidResults",
    "ROW_FIELDS",
    "SCHEMA",
    "SCHEMA_VERSION",
    "append_rows",
    "check_row",
    "leaderboard",
    "load_results",
    "row_from_trial",
    "write_results",
]
