"""Motion synthesis and editing on the common body parts: authored motions from contact plans,
splicing, arm edits and looping.

Everything here takes or returns a :class:`~meshmimic_envs.human.HumanMotion` (``human/`` holds the
container, the importers, the skeleton conventions and the body proxy). One job a module:

| module | job |
|---|---|
| ``plan`` | :class:`ContactPlan`: phases, contacts, boxes, flights |
| ``trajectory`` | pelvis path (Hermite + ballistic), min-jerk ramps, keyframes, foot/hand targets |
| ``ik`` | elementary rotations and analytic two-bone IK |
| ``skeleton`` | :class:`AuthoredSkeleton` (segment lengths), measuring one on a capture |
| ``author`` | a plan -> a motion (targets, IK, reach and box-clearance checks) |
| ``jump``, ``vault`` | generators: :func:`author_jump_onto_box`, :func:`author_safety_vault` |
| ``blend`` | length-keeping cross-fades and :func:`splice` |
| ``splice`` | :func:`prepend_jump_onto_box` (an authored jump in front of a capture) |
| ``arm`` | :func:`free_arm`: one arm replaced by a donor frame's, carried with the torso |
| ``edit`` | :func:`edit_capture`: a scene recipe's edits of a capture |
| ``loop`` | :func:`loop_motion`: the best gait cycle repeated |
"""

from meshmimic_envs.motions.arm import ArmEdit, best_donor, free_arm
from meshmimic_envs.motions.blend import blend_poses, splice
from meshmimic_envs.motions.edit import edit_capture
from meshmimic_envs.motions.ik import two_bone_ik
from meshmimic_envs.motions.jump import author_jump_onto_box
from meshmimic_envs.motions.loop import GaitCycle, find_cycle, loop_motion
from meshmimic_envs.motions.plan import EFFECTORS, AuthoredMotion, Box, Contact, ContactPlan, Phase
from meshmimic_envs.motions.skeleton import (
    DEFAULT_SKELETON,
    AuthoredSkeleton,
    skeleton_of,
    to_body_parts,
)
from meshmimic_envs.motions.splice import PrependJump, SpliceReport, prepend_jump_onto_box
from meshmimic_envs.motions.vault import author_safety_vault

__all__ = [
    "DEFAULT_SKELETON",
    "EFFECTORS",
    "ArmEdit",
    "AuthoredMotion",
    "AuthoredSkeleton",
    "Box",
    "Contact",
    "ContactPlan",
    "GaitCycle",
    "Phase",
    "PrependJump",
    "SpliceReport",
    "author_jump_onto_box",
    "author_safety_vault",
    "best_donor",
    "blend_poses",
    "edit_capture",
    "find_cycle",
    "free_arm",
    "loop_motion",
    "prepend_jump_onto_box",
    "skeleton_of",
    "splice",
    "to_body_parts",
    "two_bone_ik",
]
