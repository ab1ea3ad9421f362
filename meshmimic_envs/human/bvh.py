"""BVH (Biovision Hierarchy) importer: parse, forward kinematics, units, axes -> HumanMotion.

The format: a ``HIERARCHY`` section of nested ``ROOT``/``JOINT``/``End Site`` blocks, each with an
``OFFSET x y z`` (the joint's position in its parent's frame at rest) and, except end sites,
``CHANNELS n name...`` (any of ``Xposition Yposition Zposition Xrotation Yrotation Zrotation``,
in any order, usually 6 for the root and 3 for the others), then a ``MOTION`` section with
``Frames: N``, ``Frame Time: dt`` and N lines of the concatenated channel values (degrees).

Forward kinematics, per joint j with parent p (the convention of the BVH specification, Blender and
MotionBuilder), rotation channels applied in file order as intrinsic rotations:

    R_j = R_p @ Rot(c_1) @ Rot(c_2) @ ...
    x_j = x_p + R_p @ t_j,   t_j = OFFSET with the axes that have position channels replaced by
                             the channel values

so ``CHANNELS 3 Zrotation Xrotation Yrotation`` gives ``Rz(a) Rx(b) Ry(c)``. End sites are joints
named ``<parent>_end`` placed at their offset.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from meshmimic_envs.errors import InvalidMotion, NameNotFound
from meshmimic_envs.human.motion import HumanMotion
from meshmimic_envs.human.skeletons import map_body_parts

CMU_METRES_PER_UNIT = 0.056444
"""The CMU mocap BVH scale: 1 unit = 0.056444 m (1/0.45 inch * 0.0254 m)."""

UNIT_CANDIDATES: dict[str, float] = {
    "m": 1.0,
    "cm": 0.01,
    "mm": 0.001,
    "cmu": CMU_METRES_PER_UNIT,
    "inch": 0.0254,
}
"""Unit name -> metres per unit, tried by the scale auto-detection."""

NOMINAL_HEIGHT_M = 1.70
"""Height a rest skeleton is assumed to have when detecting its unit, m."""

_CHANNELS = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")


@dataclass(frozen=True)
class BvhJoint:
    """One joint of a BVH hierarchy (end sites included, with no channels)."""

    name: str
    parent: int  # index into BvhData.joints, -1 for a root
    offset: np.ndarray  # (3,) file units, parent frame
    channels: tuple[str, ...]
    first_channel: int  # column of channels[0] in BvhData.values
    is_end_site: bool = False


@dataclass(frozen=True)
class BvhData:
    """A parsed BVH file, in file units and file axes."""

    path: str
    joints: tuple[BvhJoint, ...]
    frame_time: float  # s
    values: np.ndarray  # (T, C) channel values, rotations in degrees

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def fps(self) -> float:
        """``1 / frame_time``, snapped to a whole number within 1e-3 (Frame Time is printed to ~7
        digits)."""
        fps = 1.0 / self.frame_time
        return float(round(fps)) if abs(fps - round(fps)) < 1e-3 else fps


class _Lines:
    """Token reader that remembers line numbers for error messages."""

    def __init__(self, text: str, where: str):
        self.where = where
        self.tokens: list[tuple[str, int]] = []
        self.lines = text.splitlines()
        self.pos = 0
        self.motion_line = None
        for lineno, line in enumerate(self.lines, start=1):
            words = line.split()
            if words and words[0].upper() == "MOTION":
                self.motion_line = lineno
                self.tokens.append(("MOTION", lineno))
                break
            self.tokens.extend((w, lineno) for w in words)

    def error(self, msg: str, lineno: int | None = None) -> InvalidMotion:
        if lineno is None:
            lineno = self.tokens[min(self.pos, len(self.tokens) - 1)][1] if self.tokens else 1
        return InvalidMotion(f"{self.where}: line {lineno}: {msg}")

    def next(self, what: str) -> tuple[str, int]:
        if self.pos >= len(self.tokens):
            last = self.tokens[-1][1] if self.tokens else 1
            raise self.error(f"unexpected end of the hierarchy, expected {what}", last)
        tok = self.tokens[self.pos]
        self.pos += 1
        return tok

    def expect(self, word: str) -> int:
        tok, lineno = self.next(repr(word))
        if tok.upper() != word.upper():
            raise self.error(f"expected {word!r}, found {tok!r}", lineno)
        return lineno

    def number(self, what: str) -> float:
        tok, lineno = self.next(what)
        try:
            val = float(tok)
        except ValueError:
            raise self.error(f"{what} is not a number: {tok!r}", lineno) from None
        if not math.isfinite(val):
            raise self.error(f"{what} is not finite: {tok!r}", lineno)
        return val


def _parse_joint(
    r: _Lines, name: str, parent: int, joints: list[BvhJoint], ncols: list[int], is_end: bool
) -> None:
    r.expect("{")
    r.expect("OFFSET")
    offset = np.array([r.number(f"OFFSET {a} of {name!r}") for a in "xyz"])
    channels: tuple[str, ...] = ()
    if not is_end:
        tok, lineno = r.next("CHANNELS")
        if tok.upper() != "CHANNELS":
            raise r.error(f"expected 'CHANNELS' for joint {name!r}, found {tok!r}", lineno)
        tok, lineno = r.next("channel count")
        if not tok.isdigit() or not 0 <= int(tok) <= 6:
            raise r.error(f"channel count of joint {name!r} must be 0..6, got {tok!r}", lineno)
        chans = []
        for _ in range(int(tok)):
            ch, lineno = r.next("channel name")
            canon = next((c for c in _CHANNELS if c.lower() == ch.lower()), None)
            if canon is None:
                raise r.error(
                    f"joint {name!r} has unknown channel {ch!r}; valid: {', '.join(_CHANNELS)}",
                    lineno,
                )
            if canon in chans:
                raise r.error(f"joint {name!r} repeats channel {canon}", lineno)
            chans.append(canon)
        channels = tuple(chans)
    index = len(joints)
    joints.append(BvhJoint(name, parent, offset, channels, ncols[0], is_end))
    ncols[0] += len(channels)
    while True:
        tok, lineno = r.next("'JOINT', 'End Site' or '}'")
        up = tok.upper()
        if up == "}":
            return
        if up == "JOINT":
            child, _ = r.next("joint name")
            _parse_joint(r, child, index, joints, ncols, False)
        elif up == "END":
            r.expect("Site")
            end_name = f"{name}_end"
            taken = {j.name for j in joints}
            k = 2
            while end_name in taken:  # a second End Site under one joint
                end_name, k = f"{name}_end{k}", k + 1
            _parse_joint(r, end_name, index, joints, ncols, True)
        elif is_end:
            raise r.error(
                f"expected '}}' closing the end site of {name[:-4]!r}, found {tok!r}", lineno
            )
        else:
            raise r.error(
                f"expected 'JOINT', 'End Site' or '}}' in joint {name!r}, found {tok!r}", lineno
            )


def parse_bvh(text: str, where: str = "<bvh>") -> BvhData:
    """Parse BVH text. ``where`` names the source in error messages.

    Raises:
        InvalidMotion: a syntax error, a missing ``MOTION`` section, a wrong number of values on a
        frame line,
            a non-numeric or non-finite value, or a frame count that disagrees with ``Frames:``;
            the message
            names the file, the line and the field.
    """
    r = _Lines(text, where)
    r.expect("HIERARCHY")
    joints: list[BvhJoint] = []
    ncols = [0]
    while r.pos < len(r.tokens) and r.tokens[r.pos][0] != "MOTION":
        tok, lineno = r.next("'ROOT'")
        if tok.upper() != "ROOT":
            raise r.error(f"expected 'ROOT' or 'MOTION', found {tok!r}", lineno)
        name, _ = r.next("root name")
        if name in {j.name for j in joints}:
            raise r.error(f"duplicate joint name {name!r}", lineno)
        _parse_joint(r, name, -1, joints, ncols, False)
    if not joints:
        raise r.error("the hierarchy has no ROOT")
    names = [j.name for j in joints]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup is not None:
        raise InvalidMotion(f"{where}: HIERARCHY: duplicate joint name {dup!r}")
    if r.motion_line is None:
        last = len(r.lines)
        raise InvalidMotion(
            f"{where}: line {last}: the MOTION section is missing (after the hierarchy)"
        )

    lines = r.lines
    i = r.motion_line  # index of the line after MOTION

    def header(key: str) -> tuple[str, int]:
        nonlocal i
        while i < len(lines) and not lines[i].strip():
            i += 1
        if i >= len(lines):
            raise InvalidMotion(
                f"{where}: line {len(lines)}: expected '{key}' after MOTION, found end of file"
            )
        line = lines[i]
        i += 1
        if not line.strip().lower().startswith(key.lower()):
            raise InvalidMotion(
                f"{where}: line {i}: expected '{key} ...', found {line.strip()[:40]!r}"
            )
        return line.split(":", 1)[1].strip() if ":" in line else "", i

    frames_txt, ln = header("Frames:")
    try:
        num_frames = int(frames_txt)
    except ValueError:
        raise InvalidMotion(
            f"{where}: line {ln}: Frames is not an integer: {frames_txt!r}"
        ) from None
    if num_frames < 1:
        raise InvalidMotion(f"{where}: line {ln}: Frames must be >= 1, got {num_frames}")
    dt_txt, ln = header("Frame Time:")
    try:
        frame_time = float(dt_txt)
    except ValueError:
        raise InvalidMotion(f"{where}: line {ln}: Frame Time is not a number: {dt_txt!r}") from None
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise InvalidMotion(f"{where}: line {ln}: Frame Time must be > 0 s, got {dt_txt!r}")

    n_ch = ncols[0]
    col_names = [f"{j.name}.{c}" for j in joints for c in j.channels]
    # One split per line, one C-level float conversion for the block; the slow per-line path runs
    # only to name the bad line and field.
    linenos = [ln for ln in range(i + 1, len(lines) + 1) if lines[ln - 1].strip()]
    rows = [lines[ln - 1].split() for ln in linenos]
    if len(rows) > num_frames:
        raise InvalidMotion(
            f"{where}: line {linenos[num_frames]}: more frame lines than Frames: {num_frames}"
        )
    for k, (lineno, words) in enumerate(zip(linenos, rows, strict=True)):
        if len(words) != n_ch:
            raise InvalidMotion(
                f"{where}: line {lineno}: frame {k} has {len(words)} values, expected "
                f"{n_ch} (the sum of the CHANNELS counts)"
            )
    if len(rows) != num_frames:
        raise InvalidMotion(
            f"{where}: line {len(lines)}: the file has {len(rows)} frame lines but Frames: "
            f"{num_frames}"
        )
    try:
        values = np.array(rows, dtype=float).reshape(num_frames, n_ch)
    except ValueError:
        for k, (lineno, words) in enumerate(zip(linenos, rows, strict=True)):
            bad = next((c for c, w in enumerate(words) if not _is_float(w)), None)
            if bad is not None:
                raise InvalidMotion(
                    f"{where}: line {lineno}: frame {k} field {col_names[bad]} is not a "
                    f"number: {words[bad]!r}"
                ) from None
        raise
    finite = np.isfinite(values)
    if not finite.all():
        k, bad = (int(x) for x in np.argwhere(~finite)[0])
        raise InvalidMotion(
            f"{where}: line {linenos[k]}: frame {k} field {col_names[bad]} is not finite: "
            f"{rows[k][bad]!r}"
        )
    return BvhData(where, tuple(joints), frame_time, values)


def _is_float(word: str) -> bool:
    try:
        float(word)
    except ValueError:
        return False
    return True


def read_bvh(path: str | os.PathLike) -> BvhData:
    """Read and parse a BVH file (see :func:`parse_bvh`)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InvalidMotion(f"{path}: cannot read the BVH file: {exc}") from exc
    return parse_bvh(text, str(path))


def _axis_rotation(axis: str, angle: np.ndarray) -> np.ndarray:
    """``(T, 3, 3)`` rotation matrices about ``axis`` ('X'|'Y'|'Z') by ``angle`` (T,) radians."""
    c, s = np.cos(angle), np.sin(angle)
    one, zero = np.ones_like(c), np.zeros_like(c)
    if axis == "X":
        rows = [[one, zero, zero], [zero, c, -s], [zero, s, c]]
    elif axis == "Y":
        rows = [[c, zero, s], [zero, one, zero], [-s, zero, c]]
    else:
        rows = [[c, -s, zero], [s, c, zero], [zero, zero, one]]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def bvh_forward_kinematics(data: BvhData, values: np.ndarray | None = None) -> np.ndarray:
    """``(T, J, 3)`` joint positions in file units and axes (see the module docstring for the
    formula).

    ``values`` (T, C) replaces the file's channel values; ``rest_values(data)`` gives the rest pose.
    """
    vals = data.values if values is None else np.asarray(values, dtype=float)
    t = vals.shape[0]
    rot_w = np.empty((len(data.joints), t, 3, 3))
    pos_w = np.empty((t, len(data.joints), 3))
    for j, joint in enumerate(data.joints):
        trans = np.broadcast_to(joint.offset, (t, 3)).copy()
        rot = np.broadcast_to(np.eye(3), (t, 3, 3)).copy()
        for k, ch in enumerate(joint.channels):
            col = vals[:, joint.first_channel + k]
            axis = ch[0]
            if ch.endswith("position"):
                trans[:, "XYZ".index(axis)] = col
            else:
                rot = rot @ _axis_rotation(axis, np.deg2rad(col))
        if joint.parent < 0:
            pos_w[:, j] = trans
            rot_w[j] = rot
        else:
            parent_rot = rot_w[joint.parent]
            pos_w[:, j] = pos_w[:, joint.parent] + np.einsum("tab,tb->ta", parent_rot, trans)
            rot_w[j] = parent_rot @ rot
    return pos_w


def rest_values(data: BvhData) -> np.ndarray:
    """``(1, C)`` channel values of the rest pose: rotations 0, position channels at the OFFSET."""
    vals = np.zeros((1, data.values.shape[1]))
    for joint in data.joints:
        for k, ch in enumerate(joint.channels):
            if ch.endswith("position"):
                vals[0, joint.first_channel + k] = joint.offset["XYZ".index(ch[0])]
    return vals


def _unit_axis(vec: np.ndarray) -> np.ndarray:
    """The signed coordinate axis nearest to ``vec``."""
    out = np.zeros(3)
    k = int(np.argmax(np.abs(vec)))
    out[k] = 1.0 if vec[k] >= 0 else -1.0
    return out


def bvh_to_world_rotation(
    rest: np.ndarray,
    joint_names: tuple[str, ...],
    parts: dict[str, str],
    up: Literal["y", "z", "auto"],
) -> np.ndarray:
    """``(3, 3)`` proper rotation from file axes to the world frame (z up, x forward, y left).

    Up: ``"y"`` or ``"z"`` as given, ``"auto"`` the coordinate axis nearest to pelvis -> head of
    the rest
    pose. Forward: left x up, with left the coordinate axis nearest to right hip -> left hip at
    rest (so the
    rest pose faces +x); without hips, the BVH habit (Y up faces +Z, Z up faces -Y) is assumed.
    """
    idx = {n: i for i, n in enumerate(joint_names)}
    if up == "auto":
        if "pelvis" in parts and "head" in parts:
            up_f = _unit_axis(rest[idx[parts["head"]]] - rest[idx[parts["pelvis"]]])
        else:
            up_f = np.array([0.0, 1.0, 0.0])
    elif up in ("y", "z"):
        up_f = np.array([0.0, 1.0, 0.0]) if up == "y" else np.array([0.0, 0.0, 1.0])
    else:
        raise NameNotFound("up axis", up, ("y", "z", "auto"))
    left_f = None
    if "left_hip" in parts and "right_hip" in parts:
        lr = rest[idx[parts["left_hip"]]] - rest[idx[parts["right_hip"]]]
        lr = lr - np.dot(lr, up_f) * up_f
        if np.linalg.norm(lr) > 1e-9:
            left_f = _unit_axis(lr)
    if left_f is None or abs(np.dot(left_f, up_f)) > 0.5:
        fwd_f = np.array([0.0, 0.0, 1.0]) if up_f[1] != 0 else np.array([0.0, -1.0, 0.0])
        left_f = np.cross(up_f, fwd_f)
    fwd_f = np.cross(left_f, up_f)
    return np.stack([fwd_f, left_f, up_f])  # rows: world x, y, z in file coordinates


def detect_scale(rest_height_units: float) -> tuple[str, float]:
    """``(unit, metres per unit)`` of :data:`UNIT_CANDIDATES` giving a rest height nearest (in
    ratio) 1.7 m."""
    if not rest_height_units > 0:
        raise InvalidMotion(
            f"the rest skeleton has height {rest_height_units}: cannot detect its unit"
        )
    return min(
        UNIT_CANDIDATES.items(),
        key=lambda kv: abs(math.log(rest_height_units * kv[1] / NOMINAL_HEIGHT_M)),
    )


def load_bvh(
    path: str | os.PathLike,
    *,
    up: Literal["y", "z", "auto"] = "auto",
    scale: float | None = None,
    parts: dict[str, str] | None = None,
    convention: str | None = None,
    strict: bool = True,
    rest_pose: bool = False,
) -> HumanMotion:
    """Load a BVH file as a :class:`HumanMotion` (world frame z up, x forward, metres).

    Args:
        path: the ``.bvh`` file.
        up: the file's up axis; ``"auto"`` takes the rest pose's pelvis -> head direction.
        scale: metres per file unit; ``None`` detects it from the rest skeleton's height (extent
        along the up
            axis) among m, cm, mm, inch and the CMU unit (0.056444 m), taking the one nearest 1.7 m.
        parts: body part -> joint entries overriding the detected naming convention.
        convention: a convention of :mod:`~meshmimic_envs.human.skeletons` (``None``: detect).
        strict: require every body part to be mapped.
        rest_pose: return the one-frame rest pose (rotations zero, translations the OFFSETs)
            instead of the motion, in the same world frame and units.

    The world frame is the file frame rotated so that the rest pose stands along +z facing +x; no
    translation is applied. Joint names are the file's, end sites as ``<parent>_end``; ``source``
    records
    the file, the scale and the up axis used.

    Raises:
        InvalidMotion: a malformed file (see :func:`parse_bvh`) or a bad ``scale``.
        NameNotFound: with ``strict``, a body part that no joint matches (the message lists the
        joints).
    """
    data = read_bvh(path)
    names = data.joint_names
    body_parts = map_body_parts(
        names, convention=convention, overrides=parts, required=None, where=str(path)
    )
    rest = bvh_forward_kinematics(data, rest_values(data))[0]
    rot = bvh_to_world_rotation(rest, names, body_parts, up)
    rest_w = rest @ rot.T
    if scale is None:
        unit, scale = detect_scale(float(np.ptp(rest_w[:, 2])))
    else:
        unit = "given"
        if not (math.isfinite(scale) and scale > 0):
            raise InvalidMotion(f"{path}: scale must be > 0 metres per unit, got {scale}")
    if strict:
        body_parts = map_body_parts(names, convention=convention, overrides=parts, where=str(path))
    pos_w = scale * ((rest[None] if rest_pose else bvh_forward_kinematics(data)) @ rot.T)
    up_name = "xyz"[int(np.argmax(np.abs(rot[2])))]
    source = f"{path} (BVH, {scale:g} m/unit [{unit}], up {up_name})"
    return HumanMotion(names, pos_w, data.fps, body_parts, source=source)
