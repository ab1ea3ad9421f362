"""Human motion: the :class:`HumanMotion` container, importers (53-joint mocap, BVH), skeleton
naming conventions and a body surface proxy. Synthesis and editing live in
:mod:`meshmimic_envs.motions`."""

from meshmimic_envs.human.bvh import load_bvh, read_bvh  # noqa: F401
from meshmimic_envs.human.files import MOTION_FORMATS, load_motion_file  # noqa: F401
from meshmimic_envs.human.mocap import MOCAP53_JOINTS, load_climb, load_mocap_npy  # noqa: F401
from meshmimic_envs.human.motion import BODY_PARTS, HumanMotion  # noqa: F401
from meshmimic_envs.human.skeletons import SKELETON_CONVENTIONS, map_body_parts  # noqa: F401
from meshmimic_envs.human.surface import body_surface_points, capsules  # noqa: F401
