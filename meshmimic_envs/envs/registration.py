"""Gymnasium registration of ``MeshMimic-<Scene>-v0`` and ``MeshMimic-<Scene>-NoStateEst-v0``, and
the one function that names env ids.

Called on ``import meshmimic_envs``. Cheap by design: it lists the scene folders under
``datasets_root()`` (a directory listing, no file reads) and registers the eight canonical scenes
whether built or not; making an env of an unbuilt scene raises
:class:`~meshmimic_envs.scenes.SceneNotBuilt` with the build command.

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
    ids = env_ids(name)
    for id_, state_estimation in zip(ids, (True, False), strict=True):
        gym.registry.pop(id_, None)
        gym.register(
            id=id_,
            entry_point=ENTRY_POINT,
            kwargs={**kwargs, "state_estimation": state_estimation},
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
