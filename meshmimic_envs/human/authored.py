"""Moved to :mod:`meshmimic_envs.motions` (``jump``, ``vault``, ``plan``); kept as a name because
committed scene clips and cards cite ``meshmimic_envs.human.authored`` as their provenance."""

from meshmimic_envs.motions import (  # noqa: F401
    AuthoredMotion,
    ContactPlan,
    author_jump_onto_box,
    author_safety_vault,
)
