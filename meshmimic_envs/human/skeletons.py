"""Mapping of common skeleton naming conventions onto
:data:`~meshmimic_envs.human.motion.BODY_PARTS`.

A skeleton's joints are named by the tool that made it. The same name can mean different joints in
two
conventions (MotionBuilder's ``LeftShoulder`` is the clavicle, 3ds Max's ``LeftShoulder`` the
shoulder joint),
so a skeleton is matched against each convention as a whole and the one that maps the most body
parts wins.

Names are compared after normalisation: a namespace prefix is dropped (``mixamorig:LeftArm`` ->
``LeftArm``,
``Armature|hand.L`` -> ``hand.L``), then case and every non-alphanumeric character are ignored
(``hand.L``, ``hand_l`` and ``HAND-L`` are the same name). BVH end sites appear as ``<parent>_end``.

Conventions (``name``: who uses it; legs; arms):

- ``motionbuilder``: CMU (cgspeed BVH), LAFAN1, Mixamo (``mixamorig:``), the 53-joint climbing
  mocap; LeftUpLeg, LeftLeg, LeftFoot, LeftToeBase/LeftToe; LeftArm, LeftForeArm, LeftHand.
- ``3dsmax``: 3ds Max style BVH (CMU 127_34 in the cgspeed set); LeftHip, LeftKnee, LeftAnkle,
  LeftToe; LeftShoulder, LeftElbow, LeftWrist.
- ``smpl``: SMPL / SMPL-X / AMASS joints; left_hip (L_Hip), left_knee, left_ankle, left_foot;
  left_shoulder, left_elbow, left_wrist.
- ``rigify``: Blender's Rigify metarig; thigh.L, shin.L, foot.L, toe.L; upper_arm.L, forearm.L,
hand.L.
- ``unreal``: Unreal Engine mannequin; thigh_l, calf_l, foot_l, ball_l; upperarm_l, lowerarm_l,
hand_l.
- ``asf``: CMU ASF/AMC bone names; lfemur, ltibia, lfoot, ltoes; lhumerus, lradius, lwrist.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence

from meshmimic_envs.errors import NameNotFound
from meshmimic_envs.human.motion import BODY_PARTS

# Templates: "{Side}" -> Left/Right, "{S}" -> L/R, "{s}" -> l/r (case is ignored after
# normalisation anyway).
_CONVENTION_TEMPLATES: dict[str, dict[str, tuple[str, ...]]] = {
    "motionbuilder": {
        "pelvis": ("Hips", "Pelvis"),
        "spine": ("Spine3", "Spine2", "Spine1", "Spine", "Chest"),
        "head": ("Head",),
        "shoulder": ("{Side}Arm",),
        "elbow": ("{Side}ForeArm",),
        "hand": ("{Side}Hand",),
        "hip": ("{Side}UpLeg",),
        "knee": ("{Side}Leg",),
        "ankle": ("{Side}Foot",),
        "toe": ("{Side}ToeBase", "{Side}Toe", "{Side}Toe_End", "{Side}Foot_end"),
    },
    "3dsmax": {
        "pelvis": ("Hips", "Pelvis"),
        "spine": ("Chest2", "Chest", "Spine3", "Spine2", "Spine1", "Spine"),
        "head": ("Head",),
        "shoulder": ("{Side}Shoulder",),
        "elbow": ("{Side}Elbow",),
        "hand": ("{Side}Wrist", "{Side}Hand"),
        "hip": ("{Side}Hip",),
        "knee": ("{Side}Knee",),
        "ankle": ("{Side}Ankle",),
        "toe": ("{Side}Toe", "{Side}ToeBase", "{Side}Ankle_end"),
    },
    "smpl": {
        "pelvis": ("Pelvis", "Hips"),
        "spine": ("Spine3", "Spine2", "Spine1"),
        "head": ("Head",),
        "shoulder": ("{Side}_Shoulder", "{S}_Shoulder"),
        "elbow": ("{Side}_Elbow", "{S}_Elbow"),
        "hand": ("{Side}_Wrist", "{S}_Wrist"),
        "hip": ("{Side}_Hip", "{S}_Hip"),
        "knee": ("{Side}_Knee", "{S}_Knee"),
        "ankle": ("{Side}_Ankle", "{S}_Ankle"),
        "toe": ("{Side}_Foot", "{S}_Foot", "{Side}_Ankle_end", "{S}_Ankle_end"),
    },
    "rigify": {
        "pelvis": ("spine", "hips", "pelvis"),
        "spine": ("spine.003", "chest", "spine.002"),
        "head": ("spine.006", "head"),
        "shoulder": ("upper_arm.{S}",),
        "elbow": ("forearm.{S}",),
        "hand": ("hand.{S}",),
        "hip": ("thigh.{S}",),
        "knee": ("shin.{S}",),
        "ankle": ("foot.{S}",),
        "toe": ("toe.{S}", "foot.{S}_end"),
    },
    "unreal": {
        "pelvis": ("pelvis",),
        "spine": ("spine_05", "spine_03", "spine_02"),
        "head": ("head",),
        "shoulder": ("upperarm_{s}",),
        "elbow": ("lowerarm_{s}",),
        "hand": ("hand_{s}",),
        "hip": ("thigh_{s}",),
        "knee": ("calf_{s}",),
        "ankle": ("foot_{s}",),
        "toe": ("ball_{s}", "foot_{s}_end"),
    },
    "asf": {
        "pelvis": ("root", "hips"),
        "spine": ("thorax", "upperback"),
        "head": ("head",),
        "shoulder": ("{s}humerus",),
        "elbow": ("{s}radius",),
        "hand": ("{s}wrist",),
        "hip": ("{s}femur",),
        "knee": ("{s}tibia",),
        "ankle": ("{s}foot",),
        "toe": ("{s}toes", "{s}foot_end"),
    },
}

CONVENTION_ALIASES: dict[str, str] = {
    "cmu": "motionbuilder",
    "lafan": "motionbuilder",
    "mixamo": "motionbuilder",
    "mocap53": "motionbuilder",
    "max": "3dsmax",
    "biped": "3dsmax",
    "amass": "smpl",
    "blender": "rigify",
    "ue": "unreal",
    "mannequin": "unreal",
    "amc": "asf",
}
"""Other names accepted for the conventions."""


def _expand(templates: dict[str, tuple[str, ...]]) -> dict[str, tuple[str, ...]]:
    out: dict[str, tuple[str, ...]] = {}
    for part in BODY_PARTS:
        if part.startswith(("left_", "right_")):
            side, key = part.split("_", 1)
            subst = {"Side": side.capitalize(), "S": side[0].upper(), "s": side[0]}
            out[part] = tuple(t.format(**subst) for t in templates[key])
        else:
            out[part] = templates[part]
    return out


SKELETON_CONVENTIONS: dict[str, dict[str, tuple[str, ...]]] = {
    name: _expand(t) for name, t in _CONVENTION_TEMPLATES.items()
}
"""Convention name -> body part -> candidate joint names, in order of preference."""


def normalize_joint_name(name: str) -> str:
    """Drop a namespace prefix (``a:b``, ``a|b`` -> ``b``), lowercase, drop non-alphanumerics."""
    base = re.split(r"[:|]", name)[-1]
    return re.sub(r"[^0-9a-z]", "", base.lower())


def _resolve_convention(convention: str) -> str:
    key = convention.lower()
    key = CONVENTION_ALIASES.get(key, key)
    if key not in SKELETON_CONVENTIONS:
        raise NameNotFound(
            "skeleton convention", convention, list(SKELETON_CONVENTIONS) + list(CONVENTION_ALIASES)
        )
    return key


def _match(joint_names: Sequence[str], convention: str) -> dict[str, str]:
    by_norm: dict[str, str] = {}
    for j in joint_names:
        by_norm.setdefault(normalize_joint_name(j), j)
    parts: dict[str, str] = {}
    for part, candidates in SKELETON_CONVENTIONS[convention].items():
        for cand in candidates:
            hit = by_norm.get(normalize_joint_name(cand))
            if hit is not None:
                parts[part] = hit
                break
    return parts


def detect_convention(joint_names: Sequence[str]) -> str:
    """The convention that maps the most body parts of ``joint_names`` (ties: table order)."""
    scores = {c: len(_match(joint_names, c)) for c in SKELETON_CONVENTIONS}
    return max(scores, key=lambda c: scores[c])


def map_body_parts(
    joint_names: Sequence[str],
    *,
    convention: str | None = None,
    required: Iterable[str] | None = BODY_PARTS,
    overrides: Mapping[str, str] | None = None,
    where: str = "",
) -> dict[str, str]:
    """Body part -> joint name for a skeleton with joints ``joint_names``.

    Args:
        joint_names: the skeleton's joint names (BVH end sites as ``<parent>_end``).
        convention: one of :data:`SKELETON_CONVENTIONS` (or an alias); ``None`` detects it.
        required: parts that must be mapped; ``None`` maps what it can.
        overrides: part -> joint entries that take precedence over the convention.
        where: file or source named in error messages.

    Raises:
        NameNotFound: an unknown convention, an override naming a joint that does not exist, or a
        required
            part that no joint of the skeleton matches (the message lists the names tried and the
            joints).
    """
    joint_names = list(joint_names)
    conv = detect_convention(joint_names) if convention is None else _resolve_convention(convention)
    parts = _match(joint_names, conv)
    for part, joint in (overrides or {}).items():
        if part not in BODY_PARTS:
            raise NameNotFound("body part", part, BODY_PARTS, where)
        if joint not in joint_names:
            raise NameNotFound(f"joint (override for {part!r})", joint, joint_names, where)
        parts[part] = joint
    for part in required or ():
        if part not in parts:
            tried = ", ".join(SKELETON_CONVENTIONS[conv][part])
            loc = f"{where} " if where else ""
            raise NameNotFound(
                f"joint for body part {part!r} ({conv} names tried: {tried})",
                part,
                joint_names,
                f"{loc}skeleton; pass parts={{{part!r}: JOINT}} to map it by hand".strip(),
            )
    return {p: parts[p] for p in BODY_PARTS if p in parts}
