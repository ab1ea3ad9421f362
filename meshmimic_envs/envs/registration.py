"""Gymnasium registration of ``MeshMimic-<Scene>-v0`` and ``MeshMimic-<Scene>-NoStateEst-v0``, and
the one function that names env ids.

Called on ``import meshmimic_envs``. Cheap by design: it lists the scene folders under
``datasets_root()`` and reads each one's ``scene.json`` for the clip's length (a few KB each; no
clip or mesh is read), and registers the eight canonical scenes whether built or not; making an env
of an unbuilt scene raises :class:`~meshmimic_envs.scenes.SceneNotBuilt` with the build command.

``spec.max_episode_steps`` is the longest episode of the registered MDP: the control steps from the
clip's first frame to its last at 50 Hz (``frames_50Hz - 1``; Walk1: 600). The env truncates there
itself (``time_out``), so Gymnasium's ``TimeLimit`` wrapper, which ``gym.make`` adds, fires on the
same step and never earlier (an episode started at frame ``k`` ends ``k`` steps sooner, by the env).
It is None for an unbuilt scene; a config with another ``decimation`` changes the control rate and
keeps only the env's own truncation meaningful (pass ``max_episode_steps=`` to ``gym.make``).

These two ids per scene are the only ones (the two variants BeyondMimic registers). Everything else
is a keyword argument of ``gym.make`` / ``gym.make_vec``: ``play=True``, ``gentle=True``,
``action_offset="reference"``, ``cfg=<a TrackingCfg or its to_dict()>``. The ids of older releases
(``MeshMimic-<Scene>-{Gentle,Residual,GentleResidual}[-NoStateEst]-v0``) are not registered;
:func:`parse_env_id` still reads them (old runs), into the current id and its keyword arguments.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, field

import gymnasium as gym

from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.scenes.scene import CANONICAL_SCENES, list_scenes

ENTRY_POINT = "meshmimic_envs.envs.tracking:MeshMimicEnv"
VECTOR_ENTRY_POINT = "meshmimic_envs.envs.vector:MeshMimicVectorEnv"
NAMESPACE_PREFIX = "meshmimic_envs:"
LEGACY_VARIANTS: dict[str, dict] = {
    "Gentle": {"gentle": True},
    "Residual": {"action_offset": "reference"},
    "GentleResidual": {"gentle": True, "action_offset": "reference"},
}
"""The variant ids of older releases and the ``gym.make`` keyword arguments that replace them."""
_ID = re.compile(
    r"^MeshMimic-(?P<scene>.+?)(?:-(?P<variant>Gentle|Residual|GentleResidual))?"
    r"(?P<nse>-NoStateEst)?-v0$"
)


def env_id(scene: str, *, state_estimation: bool = True) -> str:
    """The Gymnasium id of a scene: ``MeshMimic-<scene>-v0``, or ``MeshMimic-<scene>-NoStateEst-v0``
    when ``state_estimation`` is False. Every id this package writes comes from here."""
    return f"MeshMimic-{scene}-v0" if state_estimation else f"MeshMimic-{scene}-NoStateEst-v0"


def env_ids(scene: str) -> tuple[str, str]:
    """The two ids of a scene: ``(env_id(scene), env_id(scene, state_estimation=False))``."""
    return env_id(scene), env_id(scene, state_estimation=False)


@dataclass(frozen=True)
class ParsedEnvId:
    """What a ``MeshMimic-*`` id means."""

    scene: str
    """The scene name."""
    state_estimation: bool
    """False for a ``-NoStateEst`` id."""
    kwargs: dict = field(default_factory=dict)
    """``gym.make`` keyword arguments a legacy variant id stood for (``{}`` for current ids)."""
    legacy: bool = False
    """True for an id of an older release (not registered any more)."""

    @property
    def env_id(self) -> str:
        """The current registered id (:func:`env_id`)."""
        return env_id(self.scene, state_estimation=self.state_estimation)


def parse_env_id(value: str) -> ParsedEnvId:
    """The scene, state estimation and (for a legacy variant id) ``gym.make`` keyword arguments of a
    ``MeshMimic-*`` id (a ``meshmimic_envs:`` prefix is allowed).

    Raises:
        InvalidConfig: ``value`` is no ``MeshMimic-<Scene>[-<Variant>][-NoStateEst]-v0`` id.
    """
    m = _ID.match(str(value).removeprefix(NAMESPACE_PREFIX))
    if m is None:
        raise InvalidConfig(
            f"env id {value!r} is not a MeshMimic id (MeshMimic-<Scene>-v0 or "
            "MeshMimic-<Scene>-NoStateEst-v0)"
        )
    variant = m.group("variant")
    return ParsedEnvId(
        scene=m.group("scene"),
        state_estimation=m.group("nse") is None,
        kwargs=dict(LEGACY_VARIANTS.get(variant, {})),
        legacy=variant is not None,
    )


CONTROL_HZ = 50.0
"""The registered MDP's control rate (200 Hz physics, 4 substeps), Hz."""


def max_episode_steps(folder) -> int | None:
    """Control steps from the first to the last frame of a scene folder's clip at
    :data:`CONTROL_HZ`, from its ``scene.json`` (``clip.frames``, ``clip.fps``); None when the card
    is missing or lacks them. The frame count at 50 Hz is the resampler's
    (``clips.resample``: ``floor((frames - 1) / fps * 50) + 1``)."""
    import json
    import math
    from pathlib import Path

    try:
        card = json.loads((Path(folder) / "scene.json").read_text())
        frames, fps = int(card["clip"]["frames"]), float(card["clip"]["fps"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if frames < 2 or fps <= 0:
        return None
    if abs(fps - CONTROL_HZ) > 1e-6:
        frames = int(math.floor((frames - 1) / fps * CONTROL_HZ + 1e-9)) + 1
    return frames - 1


def register_scene(
    scene: str | None = None, *, scene_dir=None, name: str | None = None
) -> tuple[str, str]:
    """Register both ids of one scene (by name under ``datasets_root()`` or by folder); returns the
    ids.

    Re-registering an id replaces it (so a test or a user can point a name at a new folder).
    """
    name = name or scene
    if name is None:
        raise ValueError("register_scene needs a scene name or name= with scene_dir=")
    kwargs = {"scene": scene} if scene_dir is None else {"scene_dir": str(scene_dir)}
    if scene_dir is not None:
        steps = max_episode_steps(scene_dir)
    else:
        from meshmimic_envs.scenes.scene import datasets_root

        steps = max_episode_steps(datasets_root() / scene)
    ids = env_ids(name)
    for id_, state_estimation in zip(ids, (True, False), strict=True):
        gym.registry.pop(id_, None)
        gym.register(
            id=id_,
            entry_point=ENTRY_POINT,
            vector_entry_point=VECTOR_ENTRY_POINT,
            kwargs={**kwargs, "state_estimation": state_estimation},
            max_episode_steps=steps,
            disable_env_checker=False,
        )
    return ids


def register_envs() -> list[str]:
    """Register the canonical scenes and every built scene folder; returns the registered ids."""
    ids: list[str] = []
    for scene in dict.fromkeys((*CANONICAL_SCENES, *list_scenes())):
        try:
            ids.extend(register_scene(scene))
        except gym.error.Error as exc:  # a folder name that is no valid id must not break imports
            msg = f"meshmimic_envs: scene folder {scene!r} not registered: {exc}"
            warnings.warn(msg, stacklevel=2)
    return ids
