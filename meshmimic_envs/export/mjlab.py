"""A built scene as an mjlab scene folder: the motion, the terrain's collision geometry, the card
and the reference's start pose, for the mjlab (MuJoCo Warp) task package in ``integrations/mjlab``.

``meshmimic export mjlab --scene CB2 --out DIR`` writes (atomically, the folder as a whole)::

    DIR/
        mjlab_scene.json  what the task reads: format, scene, motion file, floor, the terrain geoms
                          (boxes and meshes, with their contact parameters), bounds, start pose
        motion.npz        the mjlab/BeyondMimic motion at 50 Hz (mjlab's G1 control rate)
        terrain.xml       the same geoms as a MuJoCo MJCF (a world with the floor and the terrain)
        meshes/*.obj      the mesh collision pieces that are not boxes (none for box scenes)
        scene.json        the scene card, as built

The geoms are those the env builds (:func:`meshmimic_envs.terrain.mjcf.add_terrain`, the same code
path as ``MeshMimic-<Scene>-v0``), so both stacks collide with the same solids. The mjlab side
never imports this package; the format is documented in docs/formats.md ("mjlab scene folder").
"""

from __future__ import annotations

import json
import os
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np

from meshmimic_envs.atomic import atomic_dir
from meshmimic_envs.clips.kinematics import g1_body_names, qpos_from_clip
from meshmimic_envs.clips.mjlab_motion import export_mjlab_motion
from meshmimic_envs.deploy.observation import clip_at_rate
from meshmimic_envs.envs.tracking import MeshMimicEnv
from meshmimic_envs.errors import InvalidClip, InvalidDataset, InvalidTerrain
from meshmimic_envs.robots import g1
from meshmimic_envs.scenes.scene import load_scene, scene_folder
from meshmimic_envs.terrain.mjcf import (
    ROBOT_PREFIX,
    TERRAIN_FRICTION,
    TERRAIN_PREFIX,
    TERRAIN_SOLREF,
    add_terrain,
)

FORMAT = "meshmimic-mjlab-scene"
SCHEMA_VERSION = 1
SCENE_FILE = "mjlab_scene.json"
MOTION_FILE = "motion.npz"
TERRAIN_XML = "terrain.xml"
MESH_DIR = "meshes"
CARD_FILE = "scene.json"
MJLAB_FPS = 50.0
"""The rate mjlab's G1 tracking task plays a motion at: timestep 0.005 s x decimation 4. mjlab's
``MotionLoader`` reads one frame per control step and ignores the file's ``fps``."""


class MjlabSceneExists(InvalidDataset):
    """The output folder holds something and ``overwrite`` was not asked for."""


def _geom_type(geom) -> str:
    if geom.type == mujoco.mjtGeom.mjGEOM_BOX:
        return "box"
    if geom.type == mujoco.mjtGeom.mjGEOM_MESH:
        return "mesh"
    raise InvalidTerrain(f"terrain geom {geom.name!r}: unexpected type {geom.type}")


def terrain_geoms(terrain, *, coacd_cache_dir: str | os.PathLike | None = None):
    """The terrain's collision geoms as the env builds them: ``(geoms, meshes)``.

    ``geoms`` is a list of dicts (``name`` without the ``terrain/`` prefix, ``type`` ``box`` or
    ``mesh``, ``pos``, ``quat`` wxyz, box ``size`` as half extents, mesh ``mesh`` file name);
    ``meshes`` maps a mesh geom's name to ``(vertices (V, 3), faces (F, 3))`` in world metres.
    """

    spec = mujoco.MjSpec()
    names = add_terrain(spec, terrain, coacd_cache_dir=coacd_cache_dir)
    geoms, meshes = [], {}
    for full in names:
        g = spec.geom(full)
        name = full.removeprefix(TERRAIN_PREFIX)
        entry = {
            "name": name,
            "type": _geom_type(g),
            "pos": [float(v) for v in g.pos],
            "quat": [float(v) for v in g.quat],
        }
        if entry["type"] == "box":
            entry["size"] = [float(v) for v in g.size]
        else:
            m = spec.mesh(g.meshname)
            verts = np.asarray(m.uservert, dtype=np.float64).reshape(-1, 3)
            faces = np.asarray(m.userface, dtype=np.int64).reshape(-1, 3)
            entry["mesh"] = f"{MESH_DIR}/{name}.obj"
            meshes[name] = (verts, faces)
        values = [v for k in ("pos", "quat", "size") for v in entry.get(k, ())]
        if not np.all(np.isfinite(values)):
            raise InvalidTerrain(f"terrain geom {name!r} has non-finite values: {entry}")
        geoms.append(entry)
    return geoms, meshes


def _write_obj(path: Path, verts: np.ndarray, faces: np.ndarray) -> None:
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in verts]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")


def _fmt(values) -> str:
    return " ".join(repr(float(v)) for v in values)  # shortest text that reads back exactly


def terrain_mjcf(name: str, geoms: list[dict], contact: dict, *, floor: bool = True) -> str:
    """The MJCF text of a world holding the floor plane (z = 0) and the terrain geoms (meshes from
    ``meshes/``, relative to the file)."""
    root = ET.Element("mujoco", model=f"meshmimic_{name}_terrain")
    ET.SubElement(root, "compiler", meshdir=".")
    mesh_geoms = [g for g in geoms if g["type"] == "mesh"]
    if mesh_geoms:
        asset = ET.SubElement(root, "asset")
        for g in mesh_geoms:
            ET.SubElement(asset, "mesh", name=g["name"], file=g["mesh"])
    world = ET.SubElement(root, "worldbody")
    common = {
        "condim": str(contact["condim"]),
        "friction": _fmt(contact["friction"]),
        "solref": _fmt(contact["solref"]),
        "contype": "1",
        "conaffinity": "1",
    }
    if floor:
        ET.SubElement(world, "geom", name="floor", type="plane", size="0 0 0.05", **common)
    for g in geoms:
        attrs = {
            "name": g["name"],
            "type": g["type"],
            "pos": _fmt(g["pos"]),
            "quat": _fmt(g["quat"]),
        }
        if g["type"] == "box":
            attrs["size"] = _fmt(g["size"])
        else:
            attrs["mesh"] = g["name"]
        ET.SubElement(world, "geom", **attrs, **common)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"


def _motion_clip(clip, where: str):
    """The clip at :data:`MJLAB_FPS` in the G1 model order, validated."""

    clip.validate(where=where)
    if tuple(clip.joint_names) != g1.JOINT_NAMES:
        raise InvalidClip(
            f"{where}: joint_names are not the G1's in model order (mjlab's motion.npz has no "
            f"names); expected {list(g1.JOINT_NAMES)}"
        )
    if tuple(clip.body_names) != g1_body_names():
        raise InvalidClip(
            f"{where}: body_names are not the 30 G1 bodies in model order (mjlab's MotionLoader "
            f"indexes bodies by model order); expected {list(g1_body_names())}"
        )
    clip = clip_at_rate(clip, MJLAB_FPS)
    if clip.num_frames < 2:
        raise InvalidClip(f"{where}: the clip needs at least 2 frames at {MJLAB_FPS:g} Hz")
    return clip


def start_pose(clip) -> dict:
    """The reference's first frame: pelvis position and orientation (wxyz), joint angles by name,
    and the MuJoCo ``qpos`` (36,) of the G1 (free joint, then the joints in model order)."""

    qpos = qpos_from_clip(clip)[0]
    return {
        "frame": 0,
        "root_pos": [float(v) for v in qpos[:3]],
        "root_quat": [float(v) for v in qpos[3:7]],
        "joint_pos": {j: float(v) for j, v in zip(clip.joint_names, qpos[7:], strict=True)},
        "qpos": [float(v) for v in qpos],
    }


def _bounds(terrain, clip) -> list[list[float]]:
    """Axis-aligned bounds (m) of the terrain solids and every body of the clip."""
    pts = [clip.body_pos_w.reshape(-1, 3)]
    if terrain.boxes or terrain.meshes:
        pts.append(np.asarray(terrain.bounds(), dtype=np.float64).reshape(2, 3))
    allp = np.concatenate(pts)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    lo[2] = min(lo[2], 0.0)
    return [[float(v) for v in lo], [float(v) for v in hi]]


def export_mjlab_scene(
    scene: str | os.PathLike,
    out: str | os.PathLike,
    *,
    overwrite: bool = False,
    command: str = "",
) -> Path:
    """Write the mjlab scene folder of a built scene (a name under ``datasets_root()`` or a scene
    folder) to ``out``; returns ``out``.

    Raises:
        SceneNotBuilt, NameNotFound, InvalidDataset: the scene (see ``scene_folder``).
        InvalidClip: the clip fails validation or is not in the G1 model order.
        MjlabSceneExists: ``out`` holds something and ``overwrite`` is False, or ``overwrite`` is
            True but ``out`` is not an mjlab scene folder (no ``mjlab_scene.json``).
    """

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise MjlabSceneExists(f"{out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise MjlabSceneExists(f"{out} already exists; pass --overwrite to replace it")
        if not (out / SCENE_FILE).is_file():
            raise MjlabSceneExists(
                f"refusing to overwrite {out}: it is not an mjlab scene folder (no {SCENE_FILE})"
            )
    sc = load_scene(scene)
    where = str(sc.folder / "clip.npz") if sc.folder is not None else sc.name
    clip = _motion_clip(sc.clip, where)
    geoms, meshes = terrain_geoms(sc.terrain)
    contact = {"condim": 3, "friction": list(TERRAIN_FRICTION), "solref": list(TERRAIN_SOLREF)}
    floor = True  # the env always has the floor plane at z = 0 (compose_scene)
    card = dict(sc.card)
    doc = {
        "format": FORMAT,
        "schema_version": SCHEMA_VERSION,
        "scene": sc.name,
        "robot": "unitree_g1_29dof",
        "motion": MOTION_FILE,
        "fps": MJLAB_FPS,
        "num_frames": int(clip.num_frames),
        "duration_s": float((clip.num_frames - 1) / MJLAB_FPS),
        "floor": {"type": "plane", "z": 0.0} if floor else None,
        "contact": contact,
        "geoms": geoms,
        "terrain_xml": TERRAIN_XML,
        "bounds": _bounds(sc.terrain, clip),
        "start_pose": start_pose(clip),
        "joint_names": list(clip.joint_names),
        "body_names": list(clip.body_names),
        "contact_names": list(clip.contact_names),
        "card": CARD_FILE,
        "source": str(sc.folder) if sc.folder is not None else "",
        "command": command,
    }
    with atomic_dir(out) as tmp:
        export_mjlab_motion(clip, tmp / MOTION_FILE)
        if meshes:
            (tmp / MESH_DIR).mkdir()
            for name, (verts, faces) in meshes.items():
                _write_obj(tmp / MESH_DIR / f"{name}.obj", verts, faces)
        (tmp / TERRAIN_XML).write_text(terrain_mjcf(sc.name, geoms, contact, floor=floor))
        if sc.folder is not None and (sc.folder / CARD_FILE).is_file():
            shutil.copyfile(sc.folder / CARD_FILE, tmp / CARD_FILE)
        else:
            (tmp / CARD_FILE).write_text(json.dumps(card, indent=2, sort_keys=True) + "\n")
        (tmp / SCENE_FILE).write_text(json.dumps(doc, indent=2) + "\n")
        check_mjlab_scene(tmp)
    return out


def check_mjlab_scene(folder: str | os.PathLike) -> dict:
    """Read back an mjlab scene folder and check it: the JSON's fields, the motion's shapes, and
    that ``terrain.xml`` compiles with MuJoCo to the JSON's geoms. Returns the JSON.

    Raises:
        InvalidDataset: naming the file and field that is wrong.
    """
    folder = Path(folder)
    path = folder / SCENE_FILE
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InvalidDataset(f"{path}: not readable JSON: {exc}") from exc
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise InvalidDataset(f"{path}: field 'format' must be {FORMAT!r}")
    for key in ("motion", "geoms", "start_pose", "fps", "terrain_xml"):
        if key not in doc:
            raise InvalidDataset(f"{path}: field {key!r} is missing")
    with np.load(folder / doc["motion"], allow_pickle=False) as z:
        t_len = z["joint_pos"].shape[0]
        if z["joint_pos"].shape != (t_len, 29) or z["body_pos_w"].shape != (t_len, 30, 3):
            raise InvalidDataset(f"{folder / doc['motion']}: joint_pos/body_pos_w shapes wrong")
        if t_len != doc.get("num_frames"):
            raise InvalidDataset(f"{path}: num_frames {doc.get('num_frames')} != motion {t_len}")
    model = mujoco.MjModel.from_xml_path(str(folder / doc["terrain_xml"]))
    for g in doc["geoms"]:
        gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g["name"])
        if gid < 0:
            raise InvalidDataset(f"{folder / doc['terrain_xml']}: geom {g['name']!r} is missing")
        if g["type"] == "box" and not np.allclose(model.geom_size[gid], g["size"], atol=1e-9):
            raise InvalidDataset(f"{folder / doc['terrain_xml']}: geom {g['name']!r} size differs")
    return doc


def reference_contact_heights(scene: str | os.PathLike = "CB2", *, margin: float = 0.0) -> dict:
    """Kinematic replay of a scene's reference (at :data:`MJLAB_FPS`) in ``MeshMimic-<Scene>-v0``'s
    MuJoCo model: per frame and robot collision geom, the lowest contact point's height and its
    distance (m) against the floor or a terrain geom. The same record as the mjlab side's
    ``python -m meshmimic_mjlab.replay`` (``{"stack", "scene", "frames", "contacts": [[frame,
    geom, z, dist], ...], "max_contacts", "margin"}``), for :func:`compare_contact_heights`.
    ``margin`` (m) is set on the floor and terrain geoms: contacts up to that far apart count.
    """

    folder = scene_folder(scene)
    sc = load_scene(folder)
    env = MeshMimicEnv(scene_dir=folder)
    try:
        m = env.model
        d = mujoco.MjData(m)
        names = [m.geom(i).name for i in range(m.ngeom)]
        robot = {
            i: n.removeprefix(ROBOT_PREFIX)
            for i, n in enumerate(names)
            if n.startswith(ROBOT_PREFIX)
        }
        terrain = {i for i, n in enumerate(names) if n == "floor" or n.startswith(TERRAIN_PREFIX)}
        m.geom_margin[sorted(terrain)] = margin
        qpos = qpos_from_clip(_motion_clip(sc.clip, str(folder)))
        contacts, most = [], 0
        for t, q in enumerate(qpos):
            d.qpos[:] = q
            d.qvel[:] = 0.0
            mujoco.mj_forward(m, d)
            most = max(most, int(d.ncon))
            best: dict[str, tuple[float, float]] = {}
            for c in d.contact[: d.ncon]:
                g0, g1 = int(c.geom1), int(c.geom2)
                if g0 in robot and g1 in terrain:
                    r = robot[g0]
                elif g1 in robot and g0 in terrain:
                    r = robot[g1]
                else:
                    continue
                if r not in best or c.pos[2] < best[r][0]:
                    best[r] = (float(c.pos[2]), float(c.dist))
            contacts += [[t, r, z, dist] for r, (z, dist) in sorted(best.items())]
    finally:
        env.close()
    return {
        "stack": f"meshmimic (mujoco {mujoco.__version__})",
        "scene": sc.name,
        "frames": int(len(qpos)),
        "contacts": contacts,
        "max_contacts": most,
        "margin": margin,
    }


def compare_contact_heights(ours: dict, theirs: dict, *, tol: float = 1e-3) -> dict:
    """Compare two contact records (see :func:`reference_contact_heights`): the (frame, geom)
    contacts both stacks see, the largest height difference among them, and those only one stack
    reports with how deep they are. Contacts at a positive distance (inside the margin, not
    touching) are reported differently by the engines' collision routines and may be unshared; a
    contact penetrating deeper than ``tol`` must be in both. ``ok``: same
    frame count and margin, every shared contact's height within ``tol``, no unshared contact
    penetrating deeper than ``tol``."""
    a = {(int(f), g): (z, dist) for f, g, z, dist in ours["contacts"]}
    b = {(int(f), g): (z, dist) for f, g, z, dist in theirs["contacts"]}
    shared = sorted(set(a) & set(b))
    dz = [abs(a[k][0] - b[k][0]) for k in shared]
    margin = float(ours.get("margin", 0.0))
    only = [(k, a[k][1]) for k in set(a) - set(b)] + [(k, b[k][1]) for k in set(b) - set(a)]
    worst_only = max((max(-dist, 0.0) for _, dist in only), default=0.0)
    max_dz = max(dz, default=0.0)
    frames_touching = len({k[0] for k in shared})
    return {
        "frames": [ours["frames"], theirs["frames"]],
        "margin_m": margin,
        "shared_contacts": len(shared),
        "frames_with_contact": frames_touching,
        "max_height_diff_m": max_dz,
        "only_one_stack": len(only),
        "only_one_stack_max_penetration_m": worst_only,
        "tol_m": tol,
        "ok": bool(
            ours["frames"] == theirs["frames"]
            and margin == float(theirs.get("margin", 0.0))
            and shared
            and max_dz <= tol
            and worst_only <= tol
        ),
    }
