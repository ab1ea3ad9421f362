"""The reference clip: the G1 motion an environment tracks (one ``clip.npz`` per scene).

Keys are the BeyondMimic/mjlab motion keys, so a clip trains in those stacks too::

    fps                 ()          frames per second
    joint_pos           (T, 29)     rad, in ``joint_names`` order (MuJoCo model order)
    joint_vel           (T, 29)     rad/s
    body_pos_w          (T, B, 3)   m, world frame (z up)
    body_quat_w         (T, B, 4)   wxyz, world frame
    body_lin_vel_w      (T, B, 3)   m/s
    body_ang_vel_w      (T, B, 3)   rad/s, world frame
    joint_names         (29,)       str
    body_names          (B,)        str; ``body_*`` rows follow this order (all G1 bodies,
                                    model order)
    contacts            (T, C)      bool, end-effector contact with the terrain
    contact_names       (C,)        str
    terrain_id          ()          str, the scene/terrain this clip belongs to
    source              ()          str, provenance (data, licence, method)
    schema_version      ()          int
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from meshmimic_envs.atomic import atomic_path
from meshmimic_envs.errors import InvalidClip, MeshMimicError, NameNotFound
from meshmimic_envs.npio import check_npz
from meshmimic_envs.npz import savez_deterministic
from meshmimic_envs.robots import g1

SCHEMA_VERSION = 1

MAX_FPS = 1000.0
"""Highest clip frame rate accepted, Hz (the physics runs at 200 Hz; more is a unit mistake)."""
CONTROL_HZ = 50.0
"""The env's control rate, Hz: a clip must span at least one control step (two frames, 1/50 s)."""
JOINT_LIMIT_MARGIN = 0.2
"""rad beyond the G1's joint limits at which a clip is physically impossible, not just imprecise
(retargeted clips stay within 1e-3 rad; the joint stops are hard)."""

MOTION_ARRAYS = (
    "joint_pos",
    "joint_vel",
    "body_pos_w",
    "body_quat_w",
    "body_lin_vel_w",
    "body_ang_vel_w",
)
"""The float motion arrays of a clip: the BeyondMimic/mjlab ``motion.npz`` keys besides ``fps``."""
_ARRAYS = (*MOTION_ARRAYS, "contacts")


def _outside(q: np.ndarray, lim: np.ndarray, tol: float) -> tuple[int, int] | None:
    """``(frame, joint)`` of the first value of ``q`` (T, J) outside ``lim`` (J, 2) by more than
    ``tol``, or None."""
    bad = (q < lim[:, 0] - tol) | (q > lim[:, 1] + tol)
    return tuple(int(i) for i in np.argwhere(bad)[0]) if bad.any() else None


@dataclass(frozen=True, eq=False, kw_only=True)
class Clip:
    """A G1 reference motion. See the module docstring for shapes and units; quaternions are
    wxyz."""

    fps: float
    joint_pos: np.ndarray  # (T, 29) rad
    joint_vel: np.ndarray  # (T, 29) rad/s
    body_pos_w: np.ndarray  # (T, B, 3) m
    body_quat_w: np.ndarray  # (T, B, 4) wxyz
    body_lin_vel_w: np.ndarray  # (T, B, 3) m/s
    body_ang_vel_w: np.ndarray  # (T, B, 3) rad/s
    joint_names: tuple[str, ...]
    body_names: tuple[str, ...]
    contacts: np.ndarray  # (T, C) bool
    contact_names: tuple[str, ...]
    terrain_id: str = ""
    source: str = ""
    schema_version: int = SCHEMA_VERSION
    extras: dict = field(default_factory=dict)
    """Further arrays kept through save/load (for example ``root_pos_w``, ``qpos``); names are
    free."""

    def __post_init__(self) -> None:
        for name in MOTION_ARRAYS:
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=np.float64))
        object.__setattr__(self, "contacts", np.asarray(self.contacts, dtype=bool))
        for name in ("joint_names", "body_names", "contact_names"):
            object.__setattr__(self, name, tuple(str(n) for n in getattr(self, name)))
        object.__setattr__(self, "fps", float(self.fps))

    @property
    def num_frames(self) -> int:
        return self.joint_pos.shape[0]

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.num_frames - 1) / self.fps

    def body_index(self, name: str) -> int:
        try:
            return self.body_names.index(name)
        except ValueError:
            raise NameNotFound("body", name, self.body_names, "clip") from None

    def body_indices(self, names) -> np.ndarray:
        return np.array([self.body_index(n) for n in names], dtype=int)

    def validate(
        self,
        *,
        joint_limits: np.ndarray | None = None,
        where: str = "clip",
        tol: float = 1e-3,
        robot: bool = True,
    ) -> Clip:
        """Check shapes, finite values, unit quaternions, fps and (optionally) joint limits.

        With ``robot`` (the default) the clip must also be a possible G1 motion: the G1's 29 joint
        names in model order, every joint position within its limits plus
        :data:`JOINT_LIMIT_MARGIN`, and at least one control step long (2 frames and 1/50 s).

        Args:
            joint_limits: ``(29, 2)`` rad; positions outside by more than ``tol`` rad are an error.
            where: the file or name used in messages.
            tol: tolerance for joint limits (rad) and quaternion norms.

        Raises:
            InvalidClip: naming the field and the expected shape or range.
        """
        if not (np.isfinite(self.fps) and 0 < self.fps <= MAX_FPS):
            raise InvalidClip(f"{where}: fps must be > 0 and <= {MAX_FPS:g} Hz, got {self.fps}")
        t, nj, nb, nc = (
            self.num_frames,
            len(self.joint_names),
            len(self.body_names),
            len(self.contact_names),
        )
        if t < 1:
            raise InvalidClip(f"{where}: joint_pos has no frames")
        for name in _ARRAYS:
            if getattr(self, name).ndim < 2:
                raise InvalidClip(
                    f"{where}: {name} has shape {getattr(self, name).shape}, expected (T, ...)"
                )
        expected = {
            "joint_pos": (t, nj),
            "joint_vel": (t, nj),
            "body_pos_w": (t, nb, 3),
            "body_quat_w": (t, nb, 4),
            "body_lin_vel_w": (t, nb, 3),
            "body_ang_vel_w": (t, nb, 3),
            "contacts": (t, nc),
        }
        for name, shape in expected.items():
            arr = getattr(self, name)
            if arr.shape != shape:
                raise InvalidClip(
                    f"{where}: {name} has shape {arr.shape}, expected {shape} "
                    f"(T={t}, joints={nj}, bodies={nb}, contacts={nc})"
                )
            if name != "contacts" and not np.all(np.isfinite(arr)):
                frame = int(np.argwhere(~np.isfinite(arr))[0][0])
                raise InvalidClip(f"{where}: {name} has non-finite values (first at frame {frame})")
        norms = np.linalg.norm(self.body_quat_w, axis=-1)
        if np.any(np.abs(norms - 1.0) > tol):
            frame, body = np.argwhere(np.abs(norms - 1.0) > tol)[0]
            raise InvalidClip(
                f"{where}: body_quat_w is not unit (norm {norms[frame, body]:.4f} at frame "
                f"{frame}, body {self.body_names[body]!r}); quaternions are wxyz"
            )
        if len(set(self.joint_names)) != nj or len(set(self.body_names)) != nb:
            raise InvalidClip(f"{where}: joint_names or body_names has duplicates")
        if joint_limits is not None:
            lim = np.asarray(joint_limits)
            if lim.shape != (nj, 2):
                raise InvalidClip(
                    f"{where}: joint_limits has shape {lim.shape}, expected ({nj}, 2)"
                )
            if (bad := _outside(self.joint_pos, lim, tol)) is not None:
                frame, j = bad
                raise InvalidClip(
                    f"{where}: joint_pos of {self.joint_names[j]!r} is "
                    f"{self.joint_pos[frame, j]:.4f} rad at frame {frame}, outside its limits "
                    f"[{lim[j, 0]:.4f}, {lim[j, 1]:.4f}]"
                )
        if robot:
            self._validate_g1(where)
        return self

    def _validate_g1(self, where: str) -> None:

        if tuple(self.joint_names) != tuple(g1.JOINT_NAMES):
            raise InvalidClip(
                f"{where}: joint_names are not the G1's 29 joints in model order (got "
                f"{len(self.joint_names)} names, first {list(self.joint_names[:2])}); "
                f"expected {list(g1.JOINT_NAMES[:2])}, ..."
            )
        if self.num_frames < 2 or self.duration < 1.0 / CONTROL_HZ - 1e-9:
            raise InvalidClip(
                f"{where}: {self.num_frames} frame(s) at {self.fps:g} Hz "
                f"({self.duration:.4f} s) is shorter than one control step "
                f"(needs >= 2 frames and >= {1.0 / CONTROL_HZ:g} s)"
            )
        lim = _g1_joint_limits()
        if (bad := _outside(self.joint_pos, lim, JOINT_LIMIT_MARGIN)) is not None:
            frame, j = bad
            raise InvalidClip(
                f"{where}: joint_pos of {self.joint_names[j]!r} is "
                f"{self.joint_pos[frame, j]:.4g} rad at frame {frame}, outside the G1's limits "
                f"[{lim[j, 0]:.4f}, {lim[j, 1]:.4f}] by more than {JOINT_LIMIT_MARGIN} rad "
                "(a physically impossible pose)"
            )

    def slice(self, start: int, stop: int | None = None) -> Clip:
        """Frames ``start:stop`` (extras with a leading T axis are sliced too)."""
        kw = {n: getattr(self, n)[start:stop] for n in _ARRAYS}
        extras = {
            k: (v[start:stop] if np.ndim(v) and len(v) == self.num_frames else v)
            for k, v in self.extras.items()
        }
        return replace(self, **kw, extras=extras)

    def save(self, path: str | os.PathLike) -> Path:
        """Validate and write an ``.npz``, atomically (temp file in the same folder, then
        rename)."""
        path = Path(path)
        self.validate(where=str(path))
        data = {n: getattr(self, n) for n in _ARRAYS}
        data.update(
            fps=np.float64(self.fps),
            joint_names=np.array(self.joint_names),
            body_names=np.array(self.body_names),
            contact_names=np.array(self.contact_names, dtype=str),
            terrain_id=np.array(self.terrain_id),
            source=np.array(self.source),
            schema_version=np.int64(self.schema_version),
        )
        for k, v in self.extras.items():
            if k in data:
                raise InvalidClip(f"{path}: extra {k!r} collides with a clip field")
            data[k] = np.asarray(v)

        with atomic_path(path, suffix=".npz") as tmp:
            savez_deterministic(tmp, data)  # same arrays, same bytes (no zip dates)
        return path

    @staticmethod
    def load(path: str | os.PathLike, *, validate: bool = True) -> Clip:
        """Read a clip ``.npz``.

        Raises:
            InvalidClip: the file is missing, corrupt, lacks a field or fails :meth:`validate`.
        """

        path = check_npz(path, InvalidClip, "clip")
        required = ("fps",) + _ARRAYS + ("joint_names", "body_names", "contact_names")
        try:
            with np.load(path, allow_pickle=False) as z:
                missing = [k for k in required if k not in z.files]
                if missing:
                    raise InvalidClip(
                        f"{path}: field {missing[0]!r} is missing (has {sorted(z.files)})"
                    )
                for key in ("fps",) + _ARRAYS:
                    dtype = z[key].dtype
                    real = np.issubdtype(dtype, np.integer) or np.issubdtype(dtype, np.floating)
                    if not (real or (key == "contacts" and dtype.kind == "b")):
                        raise InvalidClip(
                            f"{path}: field {key!r} has dtype {dtype}, expected real numbers"
                        )
                if z["fps"].size != 1:
                    raise InvalidClip(
                        f"{path}: field 'fps' has shape {z['fps'].shape}, expected one number"
                    )
                known = set(required) | {"terrain_id", "source", "schema_version"}
                clip = Clip(
                    fps=float(z["fps"]),
                    **{n: z[n] for n in _ARRAYS},
                    joint_names=tuple(z["joint_names"].tolist()),
                    body_names=tuple(z["body_names"].tolist()),
                    contact_names=tuple(z["contact_names"].tolist()),
                    terrain_id=str(z["terrain_id"]) if "terrain_id" in z.files else "",
                    source=str(z["source"]) if "source" in z.files else "",
                    schema_version=int(z["schema_version"])
                    if "schema_version" in z.files
                    else SCHEMA_VERSION,
                    extras={k: z[k] for k in z.files if k not in known},
                )
        except MeshMimicError:
            raise
        except Exception as exc:  # corrupt zip, truncated file, pickled objects
            raise InvalidClip(
                f"{path}: not a readable clip .npz: {type(exc).__name__}: {exc}"
            ) from exc
        if clip.schema_version > SCHEMA_VERSION:
            raise InvalidClip(
                f"{path}: schema_version {clip.schema_version} is newer than this package's "
                f"{SCHEMA_VERSION}; upgrade meshmimic-envs"
            )
        return clip.validate(where=str(path)) if validate else clip


@functools.lru_cache(maxsize=1)
def _g1_joint_limits() -> np.ndarray:

    return g1.joint_limits()


CLIP_FIELDS = tuple(f.name for f in fields(Clip))
