"""Reading a MeshMimic mjlab scene folder (written by ``meshmimic export mjlab``).

The folder holds ``mjlab_scene.json`` (format ``meshmimic-mjlab-scene``, schema 1), ``motion.npz``,
``terrain.xml`` with ``meshes/`` and the scene card ``scene.json``; the format is documented in
the meshmimic-envs repository, docs/formats.md ("mjlab scene folder"). Only ``json`` and ``numpy``
are used here, so the folder can be checked without mjlab.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FORMAT = "meshmimic-mjlab-scene"
SCHEMA_VERSION = 1
SCENE_FILE = "mjlab_scene.json"
SCENE_ENV = "MESHMIMIC_MJLAB_SCENE"
"""Environment variable holding the default scene folder of the tasks."""


class SceneFolderError(ValueError):
    """A missing or malformed scene folder; the message names the file and field."""


@dataclass(frozen=True)
class SceneFolder:
    """The contents of ``mjlab_scene.json`` with paths resolved against its folder."""

    folder: Path
    doc: dict

    @property
    def name(self) -> str:
        return str(self.doc["scene"])

    @property
    def motion_file(self) -> Path:
        return self.folder / self.doc["motion"]

    @property
    def geoms(self) -> list[dict]:
        return list(self.doc["geoms"])

    @property
    def contact(self) -> dict:
        return dict(self.doc["contact"])

    @property
    def has_floor(self) -> bool:
        return self.doc.get("floor") is not None

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) axis-aligned bounds of the terrain and the motion's bodies, m."""
        return np.asarray(self.doc["bounds"], dtype=np.float64)

    @property
    def start_pose(self) -> dict:
        return dict(self.doc["start_pose"])

    @property
    def fps(self) -> float:
        return float(self.doc["fps"])

    def mesh_file(self, geom: dict) -> Path:
        return self.folder / geom["mesh"]


def _require(doc: dict, key: str, path: Path):
    if key not in doc:
        raise SceneFolderError(f"{path}: field {key!r} is missing")
    return doc[key]


def resolve_scene_dir(scene_dir: str | os.PathLike | None = None) -> Path:
    """``scene_dir``, else ``$MESHMIMIC_MJLAB_SCENE``.

    Raises:
        SceneFolderError: neither is set.
    """
    text = str(scene_dir) if scene_dir else os.environ.get(SCENE_ENV, "")
    if not text:
        raise SceneFolderError(
            f"no MeshMimic scene folder: set ${SCENE_ENV}=DIR or the task's scene_dir "
            "(`--env.scene-dir DIR` on mjlab's train/play); write DIR with "
            "`meshmimic export mjlab --scene CB2 --out DIR`"
        )
    return Path(text).expanduser()


def load_scene_folder(scene_dir: str | os.PathLike | None = None) -> SceneFolder:
    """Read and check ``mjlab_scene.json`` of ``scene_dir`` (default ``$MESHMIMIC_MJLAB_SCENE``).

    Raises:
        SceneFolderError: a missing folder or file, another format or schema, a malformed geom, or a
            motion file whose shapes are not the G1's (29 joints, 30 bodies).
    """
    folder = resolve_scene_dir(scene_dir)
    path = folder / SCENE_FILE
    if not path.is_file():
        raise SceneFolderError(
            f"{path} does not exist: {folder} is not a MeshMimic mjlab scene folder (write one with "
            "`meshmimic export mjlab --scene NAME --out DIR`)"
        )
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise SceneFolderError(f"{path}: not readable JSON: {exc}") from exc
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise SceneFolderError(f"{path}: field 'format' must be {FORMAT!r}")
    if doc.get("schema_version") != SCHEMA_VERSION:
        raise SceneFolderError(
            f"{path}: schema_version {doc.get('schema_version')!r}; this package reads "
            f"{SCHEMA_VERSION}"
        )
    for key in ("scene", "motion", "fps", "contact", "geoms", "bounds", "start_pose"):
        _require(doc, key, path)
    for i, g in enumerate(doc["geoms"]):
        where = f"{path}: geoms[{i}]"
        kind = g.get("type")
        if kind not in ("box", "mesh"):
            raise SceneFolderError(f"{where}: type {kind!r}; valid choices: box, mesh")
        for key, n in (("pos", 3), ("quat", 4)) + ((("size", 3),) if kind == "box" else ()):
            v = np.asarray(g.get(key, ()), dtype=np.float64)
            if v.shape != (n,) or not np.all(np.isfinite(v)):
                raise SceneFolderError(f"{where}: {key!r} must be {n} finite numbers")
        if kind == "mesh" and not (folder / str(g.get("mesh", ""))).is_file():
            raise SceneFolderError(f"{where}: mesh file {folder / str(g.get('mesh'))} is missing")
    motion = folder / doc["motion"]
    try:
        with np.load(motion, allow_pickle=False) as z:
            jp, bp = z["joint_pos"].shape, z["body_pos_w"].shape
    except Exception as exc:
        raise SceneFolderError(f"{motion}: not a readable motion .npz: {exc}") from exc
    if len(jp) != 2 or jp[1] != 29 or bp[1:] != (30, 3) or bp[0] != jp[0]:
        raise SceneFolderError(
            f"{motion}: joint_pos {jp} / body_pos_w {bp}; expected (T, 29) / (T, 30, 3) (the G1)"
        )
    return SceneFolder(folder=folder, doc=doc)
