"""Human motion: the :class:`HumanMotion` container, importers (53-joint mocap, BVH) and a body surface proxy."""

from meshmimic_envs.human.mocap import MOCAP53_JOINTS, load_climb, load_mocap_npy  # noqa: F401
from meshmimic_envs.human.motion import BODY_PARTS, HumanMotion  # noqa: F401
