"""Moved to :mod:`meshmimic_envs.motions.loop`; kept as a name because the committed Walk1 card
cites ``meshmimic_envs.human.loop`` as its provenance."""

from meshmimic_envs.motions.loop import GaitCycle, find_cycle, loop_motion  # noqa: F401
