"""``CaptureBundle``: what reconstruction takes from the perception models of one monocular video.

A bundle is a plain folder that scripts around the perception models (pi^3 for depth, camera poses
and intrinsics; ViTDet + SAM2 for the person's mask; a body model such as SAM3D-Body for 2D
keypoints, 3D joints and surface points) can write with numpy alone::

    DIR/bundle.json    schema_version, fps, image_size [H, W], intrinsics (3x3), joint_names,
    keypoint_joints,
                       parts, metadata
    DIR/frames.npz     per-frame arrays (see :class:`CaptureBundle`), optional ``rgb``
    DIR/truth/         optional ground truth of synthetic captures (motion.npz, terrain.obj,
    truth.npz)

Conventions: cameras are OpenCV-style (x right, y down, z forward); pixel ``(u, v)`` has its centre
    at integer
coordinates, so pixel ``[v, u]`` of a depth map looks along ``K^-1 [u, v, 1]``. The world of the
depth maps and camera poses is gravity aligned (z up, ground at z = 0) but its scale is unknown: one
"scene unit" is an unknown number of metres, the same for all frames. The body fields
(``joints_cam``, ``surface_cam``) are metric (the body model knows human size) but their distance
along the viewing ray is uncertain frame by frame. docs/capture.md describes every field.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from meshmimic_envs.errors import InvalidCapture, MeshMimicError
from meshmimic_envs.human import HumanMotion

SCHEMA_VERSION = 1

_REQUIRED_ARRAYS = (
    "depth",
    "mask",
    "cam_to_world",
    "keypoints_2d",
    "keypoint_conf",
    "joints_cam",
    "surface_cam",
    "surface_normals_cam",
    "frame_valid",
)


@dataclass(frozen=True, eq=False)
class CaptureTruth:
    """Ground truth stored beside a synthetic bundle (``DIR/truth/``).

    Attributes:
        motion_path: ``truth/motion.npz`` (a :class:`HumanMotion` file: world metres, same frames as
            the bundle).
        terrain_path: ``truth/terrain.obj`` (the scene's solids, metres; the ground z = 0 is
            implied).
        scale: metres per scene unit (multiply depth and camera translations by it to get metres).
        cam_to_world: ``(T, 4, 4)`` true camera poses, metres.
        ray_error: ``(T,)`` metres the body fields were pushed along the pelvis viewing ray.
    """

    motion_path: Path
    terrain_path: Path
    scale: float
    cam_to_world: np.ndarray  # (T, 4, 4)
    ray_error: np.ndarray  # (T,)

    def motion(self):

        return HumanMotion.load(self.motion_path)

    def terrain(self):
        """The true terrain: its primitives when ``truth/primitives.json`` lies beside the OBJ
        (exact, vectorised SDF), else the OBJ's mesh."""
        from dataclasses import replace

        from meshmimic_envs.terrain import Terrain

        if (self.terrain_path.parent / "primitives.json").is_file():
            return replace(Terrain.load(self.terrain_path), name="truth")
        return Terrain.from_mesh_files([self.terrain_path], name="truth")


@dataclass(frozen=True, eq=False)
class CaptureBundle:
    """Perception outputs of one monocular video, ``T`` frames of ``H x W`` pixels.

    Attributes:
        fps: frames per second of the video (> 0).
        intrinsics: ``(3, 3)`` pinhole matrix ``K`` shared by all frames, pixels.
        depth: ``(T, H, W)`` float32 z-depth along the optical axis, scene units (unknown scale); 0
            = no depth.
        mask: ``(T, H, W)`` bool, True on the tracked person's pixels.
        cam_to_world: ``(T, 4, 4)`` camera-to-world poses (OpenCV camera axes), translation in scene
            units.
        keypoints_2d: ``(T, K, 2)`` detected 2D keypoints ``(u, v)``, pixels.
        keypoint_conf: ``(T, K)`` keypoint confidence in [0, 1]; 0 = not seen.
        joints_cam: ``(T, J, 3)`` 3D body joints in the camera frame, metres.
        surface_cam: ``(T, S, 3)`` body surface points in the camera frame, metres.
        surface_normals_cam: ``(T, S, 3)`` their outward unit normals, camera frame.
        frame_valid: ``(T,)`` bool; False for frames the trackers dropped (their other fields are
            ignored).
        surface_valid: ``(T, S)`` bool, True where a surface point lies on the body's outer surface
            (not inside another body part); None means all True.
        joint_names: names of the ``J`` joints.
        keypoint_joints: name of the joint each of the ``K`` keypoints detects (each in
            ``joint_names``).
        parts: body part (see :data:`meshmimic_envs.human.BODY_PARTS`) -> joint name.
        surface_part: ``(S,)`` int, index into ``surface_part_names`` of the body part (bone) each
            surface point lies on, or None.
        surface_part_names: names of the surface parts (e.g. ``left_foot``; see
            :data:`meshmimic_envs.human.surface.SURFACE_BONES`); required with ``surface_part``.
        rgb: ``(T, H, W, 3)`` uint8 images, or None.
        metadata: free JSON-able dict (producer, model versions, corruption settings).
        truth: ground truth of a synthetic capture, or None.
    """

    fps: float
    intrinsics: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    cam_to_world: np.ndarray
    keypoints_2d: np.ndarray
    keypoint_conf: np.ndarray
    joints_cam: np.ndarray
    surface_cam: np.ndarray
    surface_normals_cam: np.ndarray
    frame_valid: np.ndarray
    joint_names: tuple[str, ...]
    keypoint_joints: tuple[str, ...]
    parts: dict[str, str] = field(default_factory=dict)
    surface_valid: np.ndarray | None = None
    surface_part: np.ndarray | None = None
    surface_part_names: tuple[str, ...] = ()
    rgb: np.ndarray | None = None
    metadata: dict = field(default_factory=dict)
    truth: CaptureTruth | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "joint_names", tuple(self.joint_names))
        set_(self, "keypoint_joints", tuple(self.keypoint_joints))
        set_(self, "intrinsics", np.asarray(self.intrinsics, dtype=np.float64))
        set_(self, "depth", np.asarray(self.depth, dtype=np.float32))
        set_(self, "mask", np.asarray(self.mask).astype(bool))
        set_(self, "frame_valid", np.asarray(self.frame_valid).astype(bool))
        for name in (
            "cam_to_world",
            "keypoints_2d",
            "keypoint_conf",
            "joints_cam",
            "surface_cam",
            "surface_normals_cam",
        ):
            set_(self, name, np.asarray(getattr(self, name), dtype=np.float64))
        set_(self, "surface_part_names", tuple(self.surface_part_names))
        if self.surface_valid is not None:
            set_(self, "surface_valid", np.asarray(self.surface_valid).astype(bool))
        if self.surface_part is not None:
            set_(self, "surface_part", np.asarray(self.surface_part, dtype=np.int64))
        self.validate()

    # ------------------------------------------------------------------ validation
    @property
    def num_frames(self) -> int:
        return self.depth.shape[0]

    @property
    def image_size(self) -> tuple[int, int]:
        """``(H, W)`` pixels."""
        return self.depth.shape[1], self.depth.shape[2]

    def validate(self, where: str = "CaptureBundle") -> None:
        """Check shapes, dtypes and finiteness; raise :class:`InvalidCapture` naming the field."""

        def bad(fld: str, msg: str) -> InvalidCapture:
            return InvalidCapture(f"{where}: field {fld!r} {msg}")

        if not (np.isfinite(self.fps) and self.fps > 0):
            raise bad("fps", f"must be > 0, got {self.fps}")
        if self.depth.ndim != 3 or min(self.depth.shape) < 1:
            raise bad(
                "depth", f"has shape {self.depth.shape}, expected (T, H, W) with T, H, W >= 1"
            )
        t, h, w = self.depth.shape
        j, k = len(self.joint_names), len(self.keypoint_joints)
        s = self.surface_cam.shape[1] if self.surface_cam.ndim == 3 else -1
        expected = {
            "intrinsics": (3, 3),
            "mask": (t, h, w),
            "cam_to_world": (t, 4, 4),
            "keypoints_2d": (t, k, 2),
            "keypoint_conf": (t, k),
            "joints_cam": (t, j, 3),
            "surface_cam": (t, s, 3),
            "surface_normals_cam": (t, s, 3),
            "frame_valid": (t,),
        }
        for fld, shape in expected.items():
            got = getattr(self, fld).shape
            if got != shape:
                want = "(" + ", ".join(str(d) for d in shape) + ")"
                raise bad(
                    fld, f"has shape {got}, expected {want} (T={t}, H={h}, W={w}, J={j}, K={k})"
                )
        if j < 1:
            raise bad("joint_names", "is empty")
        if s < 1:
            raise bad("surface_cam", "has no points")
        kmat = self.intrinsics
        if not (
            np.all(np.isfinite(kmat))
            and kmat[0, 0] > 0
            and kmat[1, 1] > 0
            and np.allclose(kmat[2], [0, 0, 1])
        ):
            raise bad(
                "intrinsics",
                f"is not a pinhole matrix with fx, fy > 0 and last row [0, 0, 1]: {kmat}",
            )
        if not self.frame_valid.any():
            raise bad("frame_valid", "marks every frame as dropped")
        v = self.frame_valid
        if not np.all(np.isfinite(self.depth[v])) or (self.depth[v] < 0).any():
            raise bad(
                "depth", "has negative or non-finite values in valid frames (use 0 for no depth)"
            )
        for fld in (
            "cam_to_world",
            "keypoints_2d",
            "keypoint_conf",
            "joints_cam",
            "surface_cam",
            "surface_normals_cam",
        ):
            arr = getattr(self, fld)[v]
            if not np.all(np.isfinite(arr)):
                frame = int(np.flatnonzero(v)[np.argwhere(~np.isfinite(arr))[0][0]])
                raise bad(fld, f"has non-finite values in valid frame {frame}")
        rot = self.cam_to_world[v][:, :3, :3]
        ortho = np.abs(np.einsum("tij,tkj->tik", rot, rot) - np.eye(3)).max(axis=(1, 2))
        if (ortho > 1e-4).any() or (np.abs(np.linalg.det(rot) - 1) > 1e-4).any():
            frame = int(np.flatnonzero(v)[np.argmax(ortho)])
            raise bad("cam_to_world", f"rotation of frame {frame} is not a proper rotation matrix")
        if not np.allclose(self.cam_to_world[v][:, 3], [0, 0, 0, 1]):
            raise bad("cam_to_world", "last row must be [0, 0, 0, 1]")
        conf = self.keypoint_conf[v]
        if (conf < 0).any() or (conf > 1).any():
            raise bad("keypoint_conf", "must lie in [0, 1]")
        norms = np.linalg.norm(self.surface_normals_cam[v], axis=-1)
        if np.abs(norms - 1).max() > 1e-3:
            raise bad("surface_normals_cam", "must hold unit vectors")
        for name in self.keypoint_joints:
            if name not in self.joint_names:
                raise bad("keypoint_joints", f"names {name!r}, which is not in joint_names")
        for part, joint in self.parts.items():
            if joint not in self.joint_names:
                raise bad("parts", f"maps {part!r} to {joint!r}, which is not in joint_names")
        if self.surface_valid is not None and self.surface_valid.shape != (t, s):
            raise bad("surface_valid", f"has shape {self.surface_valid.shape}, expected ({t}, {s})")
        if self.surface_part is not None:
            sp, n_names = self.surface_part, len(self.surface_part_names)
            if sp.shape != (s,) or (sp < 0).any() or (sp >= n_names).any():
                raise bad(
                    "surface_part",
                    f"must have shape ({s},) with values in [0, {n_names}) "
                    f"(len(surface_part_names)), got shape {sp.shape}",
                )
        if self.rgb is not None:
            if self.rgb.shape != (t, h, w, 3) or self.rgb.dtype != np.uint8:
                raise bad(
                    "rgb",
                    f"has shape {self.rgb.shape} and dtype {self.rgb.dtype}, expected "
                    f"({t}, {h}, {w}, 3) uint8",
                )

    # ------------------------------------------------------------------ io
    def save(self, folder: str | os.PathLike) -> Path:
        """Write ``bundle.json`` and ``frames.npz`` into ``folder`` (atomic per file; ``truth/``
        untouched)."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        header = {
            "schema_version": SCHEMA_VERSION,
            "fps": float(self.fps),
            "image_size": list(self.image_size),
            "intrinsics": self.intrinsics.tolist(),
            "joint_names": list(self.joint_names),
            "keypoint_joints": list(self.keypoint_joints),
            "parts": dict(self.parts),
            "surface_part_names": list(self.surface_part_names),
            "metadata": self.metadata,
        }
        arrays = {name: getattr(self, name) for name in _REQUIRED_ARRAYS}
        arrays["depth"] = self.depth.astype(np.float32)
        arrays["mask"] = self.mask.astype(np.uint8)
        if self.surface_part is not None:
            arrays["surface_part"] = self.surface_part
        if self.surface_valid is not None:
            arrays["surface_valid"] = self.surface_valid.astype(np.uint8)
        if self.rgb is not None:
            arrays["rgb"] = self.rgb
        _atomic_write(folder / "frames.npz", lambda p: np.savez_compressed(p, **arrays), ".npz")
        _atomic_write(
            folder / "bundle.json",
            lambda p: Path(p).write_text(json.dumps(header, indent=1)),
            ".json",
        )
        return folder

    @staticmethod
    def load(folder: str | os.PathLike) -> CaptureBundle:
        """Read a bundle folder (and its ``truth/`` when present).

        Raises:
            InvalidCapture: a file or field is missing, unreadable or malformed; the message names
                it.
        """
        folder = Path(folder)
        if not folder.is_dir():
            raise InvalidCapture(
                f"{folder}: not a capture bundle folder (expected bundle.json, frames.npz)"
            )
        hpath, fpath = folder / "bundle.json", folder / "frames.npz"
        for p in (hpath, fpath):
            if not p.is_file():
                raise InvalidCapture(f"{folder}: file {p.name!r} is missing")
        try:
            header = json.loads(hpath.read_text())
        except (OSError, ValueError) as exc:
            raise InvalidCapture(f"{hpath}: not valid JSON: {exc}") from exc
        if not isinstance(header, dict):
            raise InvalidCapture(f"{hpath}: expected a JSON object")
        for key in ("schema_version", "fps", "intrinsics", "joint_names", "keypoint_joints"):
            if key not in header:
                raise InvalidCapture(f"{hpath}: field {key!r} is missing")
        if header["schema_version"] != SCHEMA_VERSION:
            raise InvalidCapture(
                f"{hpath}: field 'schema_version' is {header['schema_version']!r}, "
                f"this reader knows {SCHEMA_VERSION}"
            )
        try:
            with np.load(fpath, allow_pickle=False) as z:
                for key in _REQUIRED_ARRAYS:
                    if key not in z.files:
                        raise InvalidCapture(
                            f"{fpath}: field {key!r} is missing (has {sorted(z.files)})"
                        )
                arrays = {key: z[key] for key in z.files}
        except MeshMimicError:
            raise
        except Exception as exc:
            raise InvalidCapture(f"{fpath}: not a readable .npz: {exc}") from exc
        try:
            intrinsics = np.asarray(header["intrinsics"], dtype=np.float64)
            fps = float(header["fps"])
        except (TypeError, ValueError) as exc:
            raise InvalidCapture(
                f"{hpath}: field 'intrinsics' or 'fps' is not numeric: {exc}"
            ) from exc
        if "image_size" in header and tuple(header["image_size"]) != tuple(
            arrays["depth"].shape[1:3]
        ):
            raise InvalidCapture(
                f"{hpath}: field 'image_size' {header['image_size']} does not match the "
                f"depth maps {tuple(arrays['depth'].shape[1:3])}"
            )
        truth = _load_truth(folder / "truth")
        try:
            return CaptureBundle(
                fps=fps,
                intrinsics=intrinsics,
                **{key: arrays[key] for key in _REQUIRED_ARRAYS},
                joint_names=tuple(header["joint_names"]),
                keypoint_joints=tuple(header["keypoint_joints"]),
                parts=dict(header.get("parts", {})),
                surface_part=arrays.get("surface_part"),
                surface_valid=arrays.get("surface_valid"),
                surface_part_names=tuple(header.get("surface_part_names", ())),
                rgb=arrays.get("rgb"),
                metadata=dict(header.get("metadata", {})),
                truth=truth,
            )
        except InvalidCapture as exc:
            raise InvalidCapture(str(exc).replace("CaptureBundle", str(folder), 1)) from None


def _load_truth(folder: Path) -> CaptureTruth | None:
    if not folder.is_dir():
        return None
    tpath = folder / "truth.npz"
    for p in (folder / "motion.npz", folder / "terrain.obj", tpath):
        if not p.is_file():
            raise InvalidCapture(f"{folder}: truth file {p.name!r} is missing")
    try:
        with np.load(tpath, allow_pickle=False) as z:
            scale, c2w, ray = float(z["scale"]), z["cam_to_world"], z["ray_error"]
    except Exception as exc:
        raise InvalidCapture(
            f"{tpath}: not a readable truth file (scale, cam_to_world, ray_error): {exc}"
        ) from exc
    return CaptureTruth(
        motion_path=folder / "motion.npz",
        terrain_path=folder / "terrain.obj",
        scale=scale,
        cam_to_world=c2w,
        ray_error=ray,
    )


def save_truth(
    folder: str | os.PathLike,
    *,
    motion,
    terrain_mesh,
    scale: float,
    cam_to_world: np.ndarray,
    ray_error: np.ndarray,
    terrain=None,
) -> Path:
    """Write ``folder/truth/{motion.npz, terrain.obj, truth.npz}`` (atomic per file), and with
    ``terrain`` (the true :class:`~meshmimic_envs.terrain.Terrain`) its ``primitives.json``."""
    truth = Path(folder) / "truth"
    truth.mkdir(parents=True, exist_ok=True)
    motion.save(truth / "motion.npz")
    _atomic_write(truth / "terrain.obj", lambda p: terrain_mesh.export(p, file_type="obj"), ".obj")
    if terrain is not None:
        _atomic_write(
            truth / "primitives.json",
            lambda p: Path(p).write_text(json.dumps(terrain.to_dict(), indent=1)),
            ".json",
        )
    _atomic_write(
        truth / "truth.npz",
        lambda p: np.savez(p, scale=scale, cam_to_world=cam_to_world, ray_error=ray_error),
        ".npz",
    )
    return truth


def save_synthetic_truth(folder: str | os.PathLike, motion, terrain, truth: dict) -> Path:
    """:func:`save_truth` of what a synthetic capture returns: the true ``motion`` and ``terrain``
    (its mesh and its primitives) and the ``truth`` dict of
    :func:`~meshmimic_envs.capture.synthetic.climb_capture` (``scale``, ``cam_to_world``,
    ``ray_error``)."""
    return save_truth(
        folder,
        motion=motion,
        terrain_mesh=terrain.mesh(),
        scale=truth["scale"],
        cam_to_world=truth["cam_to_world"],
        ray_error=truth["ray_error"],
        terrain=terrain,
    )


def _atomic_write(path: Path, write, suffix: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}-", suffix=suffix)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600 files; bundles are shared data
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def copy_truth(src: str | os.PathLike, dst: str | os.PathLike) -> None:
    """Copy the ``truth/`` folder of bundle ``src`` into bundle folder ``dst``."""
    shutil.copytree(Path(src) / "truth", Path(dst) / "truth", dirs_exist_ok=True)
