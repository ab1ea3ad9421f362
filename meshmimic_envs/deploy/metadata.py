"""A policy bundle's ``metadata.json``: :class:`BundleMetadata`, its robot constants and schema
versions, the G1 defaults (:func:`g1_metadata`), the migration of older schemas and
:func:`check_metadata`, which refuses metadata that does not match the robot
(:class:`~meshmimic_envs.errors.InvalidBundle` naming the field)."""

from __future__ import annotations

from dataclasses import MISSING, asdict, dataclass, field

import numpy as np

from meshmimic_envs.envs import contract
from meshmimic_envs.errors import InvalidBundle
from meshmimic_envs.robots import g1

BUNDLE_SCHEMA_VERSION = 2
"""Version of ``metadata.json`` this package writes (2: ``env_config``, ONNX ``metadata_props``)."""
READABLE_SCHEMA_VERSIONS = (1, 2)
"""Versions :func:`load_bundle` reads (1: migrated, see :func:`migrate_metadata`)."""
ONNX_FILE = "policy.onnx"
METADATA_FILE = "metadata.json"
CLIP_FILE = "clip.npz"
ROBOT_ID = "unitree_g1_29dof"
COMMAND_HZ = 500.0
"""Rate at which PD targets go to the motors (and the G1's LowState rate), Hz."""

NUM_JOINTS = contract.NUM_JOINTS
KNOWN_TERMS = contract.POLICY_TERMS
"""The env's ``policy`` terms the deploy observation builder can compute from robot state."""
STATE_ESTIMATION_TERMS = contract.STATE_ESTIMATION_TERMS
"""Terms that need the global torso position (motion capture); ``-NoStateEst`` policies lack them.
"""
term_size = contract.term_size
policy_layout = contract.policy_layout


def default_policy_terms(state_estimation: bool = True) -> tuple[str, ...]:
    """The env's ``policy`` term order (:func:`meshmimic_envs.envs.contract.policy_term_names`)."""
    return contract.policy_term_names(state_estimation=state_estimation)


@dataclass(kw_only=True)
class BundleMetadata:
    """The contents of ``metadata.json``. Arrays are per joint, in ``joint_names`` order."""

    joint_names: list[str]
    """The 29 actuated joints in the order of the action and of every per-joint array."""
    kp: list[float]
    """PD stiffness per joint, N m / rad."""
    kd: list[float]
    """PD damping per joint, N m s / rad."""
    default_joint_pos: list[float]
    """Default pose ``q0``, rad; PD target ``q* = q0 + action_scale * action``."""
    action_scale: list[float]
    """Action scale per joint, rad per unit action."""
    observation_terms: dict[str, list[int]]
    """Policy observation layout ``{term: [start, stop]}`` in order (the env's
    ``observation_structure``)."""
    observation_dim: int
    """Length of the policy observation vector."""
    history_steps: int = 5
    """Past reference frames in ``ref_joint_pos``/``ref_joint_vel``."""
    future_steps: int = 5
    """Future reference frames in ``ref_joint_pos``/``ref_joint_vel``."""
    anchor_body: str = g1.ANCHOR_BODY
    """The body the reference terms are expressed in (the torso)."""
    clip_id: str = ""
    """The scene (``load_scene`` name) or clip the policy tracks; ``clip.npz`` in the bundle wins.
    """
    control_hz: float = 50.0
    """Policy rate, Hz."""
    action_limit: float | None = 5.0
    """Actions are clipped to +-this (units of the action scale) (None: no clip)."""
    normalization: dict = field(default_factory=dict)
    """How the observation normaliser was baked in: ``{"baked", "clip", "epsilon"}``."""
    robot: str = ROBOT_ID
    """Robot identifier; must be ``unitree_g1_29dof``."""
    onnx_input: str = "obs"
    """Name of the ONNX input."""
    onnx_output: str = "action"
    """Name of the ONNX output."""
    source: str = ""
    """Where the policy came from (checkpoint path, reference replay of a clip)."""
    export_check: dict = field(default_factory=dict)
    """onnxruntime vs torch on random inputs at export: ``{"max_abs_diff": ..., "samples": ...}``.
    """
    env_config: dict | None = None
    """The resolved env config the policy acts in (``TrackingCfg.to_dict()``; its
    ``action_offset`` is ``"default"``, as a residual offset is baked into the ONNX graph):
    ``MeshMimicEnv(cfg=meta.env_config, play=True)`` rebuilds the env without a registry lookup.
    A schema-1 bundle gets the default MDP of its clip and terms (:func:`migrate_metadata`)."""
    schema_version: int = BUNDLE_SCHEMA_VERSION
    """Version of this format."""

    @property
    def state_estimation(self) -> bool:
        """True if the policy reads the global torso position or base linear velocity."""
        return any(t in self.observation_terms for t in STATE_ESTIMATION_TERMS)

    @property
    def decimation(self) -> int:
        """Motor commands per policy step (500 Hz / control rate)."""
        return int(round(COMMAND_HZ / self.control_hz))

    def array(self, name: str) -> np.ndarray:
        """A per-joint field as a float64 array (29,)."""
        return np.asarray(getattr(self, name), dtype=np.float64)

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict, where: str = METADATA_FILE) -> BundleMetadata:
        if not isinstance(data, dict):
            raise InvalidBundle(f"{where}: expected a JSON object, got {type(data).__name__}")
        known = {f for f in cls.__dataclass_fields__}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InvalidBundle(
                f"{where}: unknown metadata field(s) {unknown}; valid fields: {sorted(known)}"
            )
        required = [
            n
            for n, f in cls.__dataclass_fields__.items()
            if f.default is MISSING and f.default_factory is MISSING
        ]
        missing = [n for n in required if n not in data]
        if missing:
            raise InvalidBundle(f"{where}: metadata field(s) {missing} missing")
        _check_json_types(cls, data, where)
        return migrate_metadata(cls(**data))


def default_env_config(
    *,
    clip_id: str,
    state_estimation: bool,
    history_steps: int = contract.HISTORY_STEPS,
    future_steps: int = contract.FUTURE_STEPS,
) -> dict | None:
    """The ``to_dict()`` of the default tracking config of a scene (None when the env code is not
    installed, as on a robot)."""
    try:
        from meshmimic_envs.envs.config import tracking_cfg
    except ImportError:  # pragma: no cover (deploy-only install)
        return None
    cfg = tracking_cfg(scene=clip_id or None, state_estimation=state_estimation)
    cfg.history_steps, cfg.future_steps = history_steps, future_steps
    return cfg.to_dict()


def migrate_metadata(meta: BundleMetadata) -> BundleMetadata:
    """A schema-1 bundle (no ``env_config``) read as schema 2, in place: its ``env_config`` is the
    default MDP of its ``clip_id`` with its policy terms (whether it reads the state-estimation
    terms) and reference window; its training distribution was not recorded. Returns ``meta``."""
    if meta.schema_version == 1:
        if meta.env_config is None:
            meta.env_config = default_env_config(
                clip_id=meta.clip_id,
                state_estimation=meta.state_estimation,
                history_steps=meta.history_steps,
                future_steps=meta.future_steps,
            )
        meta.schema_version = BUNDLE_SCHEMA_VERSION
    return meta


def _check_json_types(cls, data: dict, where: str) -> None:
    """Each metadata value has its field's JSON type (numbers, lists of numbers, strings, objects),
    so that a value such as ``"kp": "abc"`` is named instead of failing inside a numpy cast."""
    import typing

    def is_num(v) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    for name, hint in typing.get_type_hints(cls).items():
        if name not in data:
            continue
        value = data[name]
        text = hint.__name__ if isinstance(hint, type) else str(hint)
        optional = value is None and "None" in text
        if optional:
            continue
        if hint in (int, float) or text in ("float | None", "int | None"):
            ok = is_num(value) and (hint is not int or isinstance(value, int))
        elif text == "list[float]":
            ok = isinstance(value, list) and all(is_num(v) for v in value)
        elif text == "list[str]":
            ok = isinstance(value, list) and all(isinstance(v, str) for v in value)
        elif hint is str:
            ok = isinstance(value, str)
        elif text.startswith("dict") or hint is dict:
            ok = isinstance(value, dict)
        else:
            ok = True
        if not ok:
            raise InvalidBundle(f"{where}: field {name!r} is {value!r:.80}, expected {text}")


def g1_metadata(
    *,
    terms: tuple[str, ...] | None = None,
    state_estimation: bool = True,
    history_steps: int = 5,
    future_steps: int = 5,
    clip_id: str = "",
    source: str = "",
    **overrides,
) -> BundleMetadata:
    """Metadata for a G1 policy trained with the env's defaults (BeyondMimic gains, 50 Hz)."""
    terms = tuple(terms) if terms is not None else default_policy_terms(state_estimation)
    layout = policy_layout(terms, history_steps, future_steps)
    kw = dict(
        joint_names=list(g1.JOINT_NAMES),
        kp=g1.KP.tolist(),
        kd=g1.KD.tolist(),
        default_joint_pos=g1.DEFAULT_JOINT_POS.tolist(),
        action_scale=g1.ACTION_SCALE.tolist(),
        observation_terms=layout,
        observation_dim=max(s for _, s in layout.values()),
        history_steps=history_steps,
        future_steps=future_steps,
        clip_id=clip_id,
        source=source,
    )
    kw.update(overrides)
    if kw.get("env_config") is None:
        kw["env_config"] = default_env_config(
            clip_id=clip_id,
            state_estimation=state_estimation
            if terms is None
            else any(t in terms for t in STATE_ESTIMATION_TERMS),
            history_steps=history_steps,
            future_steps=future_steps,
        )
    return BundleMetadata(**kw)


def _fail(where: str, field_name: str, why: str) -> InvalidBundle:
    return InvalidBundle(f"{where}: metadata field {field_name!r} {why}")


def check_metadata(
    meta: BundleMetadata, *, where: str = METADATA_FILE, kp_max_ratio: float = 10.0
) -> None:
    """Refuse metadata that does not match the G1 this package drives.

    Checks: ``robot``; ``joint_names`` equal to :data:`g1.JOINT_NAMES` (same order); per-joint
    arrays of length 29, finite, ``kp, kd >= 0``, ``kp <= kp_max_ratio * g1.KP`` (a guard against
    gains in the wrong units); ``action_scale > 0``; ``default_joint_pos`` inside the joint limits;
    ``control_hz`` dividing the 500 Hz command rate; observation terms known, contiguous from 0, of
    the sizes their history/future imply, adding up to ``observation_dim``.

    Raises:
        InvalidBundle: naming the first field that does not match and what was expected.
    """
    if meta.schema_version not in READABLE_SCHEMA_VERSIONS:
        raise _fail(
            where,
            "schema_version",
            f"is {meta.schema_version}, this reader knows {list(READABLE_SCHEMA_VERSIONS)}",
        )
    if meta.robot != ROBOT_ID:
        raise _fail(where, "robot", f"is {meta.robot!r}, expected {ROBOT_ID!r}")
    names = list(meta.joint_names)
    if names != list(g1.JOINT_NAMES):
        if len(names) != NUM_JOINTS:
            raise _fail(where, "joint_names", f"has {len(names)} joints, the G1 has {NUM_JOINTS}")
        i = next(i for i, (a, b) in enumerate(zip(names, g1.JOINT_NAMES, strict=True)) if a != b)
        raise _fail(
            where,
            "joint_names",
            f"differs from the robot at index {i}: {names[i]!r} != "
            f"{g1.JOINT_NAMES[i]!r} (robot order: {list(g1.JOINT_NAMES)})",
        )
    for name in ("kp", "kd", "default_joint_pos", "action_scale"):
        arr = np.asarray(getattr(meta, name), dtype=np.float64)
        if arr.shape != (NUM_JOINTS,):
            raise _fail(where, name, f"has shape {arr.shape}, expected ({NUM_JOINTS},)")
        if not np.all(np.isfinite(arr)):
            raise _fail(where, name, "has non-finite values")
    kp, kd = meta.array("kp"), meta.array("kd")
    for name, arr in (("kp", kp), ("kd", kd)):
        if np.any(arr < 0):
            j = int(np.argmin(arr))
            raise _fail(where, name, f"is negative for {names[j]!r} ({arr[j]})")
    over = kp > kp_max_ratio * g1.KP
    if np.any(over):
        j = int(np.argmax(over))
        raise _fail(
            where,
            "kp",
            f"of {names[j]!r} is {kp[j]:.2f} N m/rad, over {kp_max_ratio} x the robot's "
            f"{g1.KP[j]:.2f}",
        )
    if np.any(meta.array("action_scale") <= 0):
        raise _fail(where, "action_scale", "must be > 0 for every joint")
    lim = g1.joint_limits()
    q0 = meta.array("default_joint_pos")
    out = (q0 < lim[:, 0]) | (q0 > lim[:, 1])
    if np.any(out):
        j = int(np.argmax(out))
        raise _fail(
            where,
            "default_joint_pos",
            f"of {names[j]!r} is {q0[j]:.4f} rad, outside the joint limits "
            f"[{lim[j, 0]:.4f}, {lim[j, 1]:.4f}]",
        )
    if not (
        meta.control_hz > 0
        and abs(COMMAND_HZ / meta.control_hz - round(COMMAND_HZ / meta.control_hz)) < 1e-9
    ):
        raise _fail(
            where,
            "control_hz",
            f"is {meta.control_hz}, must divide the {COMMAND_HZ:g} Hz command rate",
        )
    if meta.history_steps < 0 or meta.future_steps < 0:
        raise _fail(where, "history_steps", "and future_steps must be >= 0")
    start = 0
    for term, span in meta.observation_terms.items():
        if term not in KNOWN_TERMS:
            raise _fail(
                where,
                "observation_terms",
                f"has unknown term {term!r}; valid terms: {list(KNOWN_TERMS)}",
            )
        if len(span) != 2 or span[0] != start:
            raise _fail(
                where,
                "observation_terms",
                f"term {term!r} has slice {span}, expected to start at {start}",
            )
        size = term_size(term, meta.history_steps, meta.future_steps)
        if span[1] - span[0] != size:
            raise _fail(
                where,
                "observation_terms",
                f"term {term!r} has {span[1] - span[0]} values, expected "
                f"{size} (history {meta.history_steps}, future "
                f"{meta.future_steps})",
            )
        start = span[1]
    if start != meta.observation_dim:
        raise _fail(
            where, "observation_dim", f"is {meta.observation_dim}, the terms add up to {start}"
        )
    if meta.action_limit is not None and not meta.action_limit > 0:
        raise _fail(where, "action_limit", f"is {meta.action_limit}, must be > 0 or null")
    if meta.env_config is not None:
        _check_env_config(meta, where)


def _check_env_config(meta: BundleMetadata, where: str) -> None:
    """The recorded env config must describe this bundle's observation and actions (read as plain
    data: the env code need not be installed)."""
    env = meta.env_config
    if not isinstance(env, dict):
        raise _fail(where, "env_config", f"is a {type(env).__name__}, expected an object")
    try:
        policy = env["observations"]["policy"]
        names = [t["term"] for t in policy.values()]
    except (KeyError, TypeError, AttributeError):
        raise _fail(where, "env_config", "has no observations.policy terms") from None
    if names != list(meta.observation_terms):
        raise _fail(
            where,
            "env_config",
            f"has the policy terms {names}, observation_terms has {list(meta.observation_terms)}",
        )
    for name in ("history_steps", "future_steps", "anchor_body", "action_limit"):
        if name in env and env[name] != getattr(meta, name):
            raise _fail(
                where,
                "env_config",
                f"has {name} {env[name]!r}, the metadata {getattr(meta, name)!r}",
            )
    if env.get("action_offset", "default") != "default":
        raise _fail(
            where,
            "env_config",
            f"has action_offset {env['action_offset']!r}; a bundle's actions are default-relative "
            "(export bakes a residual offset into the graph)",
        )
