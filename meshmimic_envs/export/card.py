"""The dataset card (``README.md``) of an exported LeRobot dataset: scene, terrain mesh, source
data, licence."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from meshmimic_envs.assets import sha256_file
from meshmimic_envs.export.layout import TERRAIN_PATH


@dataclass(kw_only=True)
class DatasetCard:
    """What the dataset card (README.md) says: what it shows, where its data came from, its
    licence."""

    title: str
    """Heading of the card."""
    scene: str = ""
    """Scene name (``datasets/<Scene>/``)."""
    description: str = ""
    """A paragraph on what the episodes show."""
    source: str = ""
    """Source data and method (mocap sequence, retargeting, policy file)."""
    licence: str = "other"
    """Licence of the data, an SPDX id where there is one (``cc-by-4.0``, ``apache-2.0``) or
    ``other``."""
    licence_note: str = ""
    """Free text on the licence (attribution requirements, upstream terms)."""
    terrain_id: str = ""
    """The terrain the episodes were recorded on."""
    command: str = ""
    """The command line that wrote the dataset."""


def dataset_card_markdown(card: DatasetCard, info: dict, root: Path) -> str:
    """Markdown with a YAML header (licence, tags, data files) in the form the hub's dataset cards
    use."""
    terrain = root / TERRAIN_PATH
    lines = [
        "---",
        f"license: {card.licence}",
        "task_categories:",
        "- robotics",
        "tags:",
        "- LeRobot",
        "- meshmimic",
        "- unitree-g1",
        "- humanoid",
        "- motion-tracking",
        "configs:",
        "- config_name: default",
        "  data_files: data/*/*.parquet",
        "---",
        "",
        f"# {card.title}",
        "",
    ]
    if card.description:
        lines += [card.description, ""]
    lines += ["| | |", "|---|---|"]
    rows = [
        ("Scene", card.scene or "-"),
        ("Terrain id", card.terrain_id or "-"),
        ("Robot", info["robot_type"]),
        (
            "Episodes / frames",
            f"{info['total_episodes']} / {info['total_frames']} at {info['fps']} fps",
        ),
        ("Source data", card.source or "-"),
        ("Licence", card.licence + (f" ({card.licence_note})" if card.licence_note else "")),
    ]
    if terrain.is_file():
        rows.append(
            (
                "Terrain mesh",
                f"`{TERRAIN_PATH}` (Wavefront OBJ, metres, z up; sha256 {sha256_file(terrain)})",
            )
        )
    if card.command:
        rows.append(("Written by", f"`{card.command}`"))
    lines += [f"| {k} | {v.replace('|', '/')} |" for k, v in rows]
    lines += ["", "## Features", "", "| key | dtype | shape |", "|---|---|---|"]
    lines += [
        f"| `{k}` | {f['dtype']} | {tuple(f['shape'])} |" for k, f in info["features"].items()
    ]
    lines += [
        "",
        "## Loading",
        "",
        "```python",
        "from meshmimic_envs.export import load_lerobot",
        "data = load_lerobot(PATH)            # pyarrow only, no network",
        "# or, with lerobot installed, offline:",
        "# HF_HUB_OFFLINE=1  LeRobotDataset(REPO_ID, root=PATH)",
        "```",
        "",
        "## meta/info.json",
        "",
        "```json",
        json.dumps({k: v for k, v in info.items() if k != "features"}, indent=2),
        "```",
        "",
    ]
    return "\n".join(lines)
