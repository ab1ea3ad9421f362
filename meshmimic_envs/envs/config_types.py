"""The tracking env's config types: term configs (mjlab style), randomisation and sampling, and
:class:`TrackingCfg`, dataclasses with units, with their JSON form.

A config is plain data: each term names its function by a key of the term registry
(:mod:`meshmimic_envs.envs.terms.registry`) with its params, so ``cfg.to_dict()`` is JSON and
``TrackingCfg.from_dict(d)`` rebuilds an equal config (``schema_version`` :data:`SCHEMA_VERSION`).
The default terms and the presets are in :mod:`meshmimic_envs.envs.config`, which re-exports
these names."""

from __future__ import annotations

import copy
import dataclasses
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

from meshmimic_envs.envs.terms import registry
from meshmimic_envs.errors import InvalidConfig, NameNotFound
from meshmimic_envs.robots import g1

SCHEMA_VERSION = 1
"""Version of the :meth:`TrackingCfg.to_dict` form."""
ACTION_OFFSETS = ("default", "reference")


class _TermCfg:
    """Shared by the term configs: ``term`` (the registry key, what JSON records) and ``func`` (the
    function it names) are kept in step; give either."""

    KIND: ClassVar[str]
    SERIALISED: ClassVar[tuple[str, ...]]

    def __post_init__(self) -> None:
        if self.term is None and self.func is None:
            raise InvalidConfig(
                f"{type(self).__name__} needs term=<a registry key>; valid keys: "
                f"{', '.join(registry.names(self.KIND))}"
            )
        if self.term is not None:
            func = registry.get(self.KIND, self.term)
            if self.func is not None and self.func is not func:
                raise InvalidConfig(
                    f"{type(self).__name__}: term {self.term!r} names "
                    f"{func.__qualname__}, func is {getattr(self.func, '__qualname__', self.func)}"
                )
            self.func = func
        else:
            self.term = registry.name_of(self.KIND, self.func)
        self.params = dict(self.params)

    def __setattr__(self, name: str, value: Any) -> None:
        object.__setattr__(self, name, value)
        if name == "term" and value is not None and "func" in self.__dict__:
            object.__setattr__(self, "func", registry.get(self.KIND, value))

    def to_dict(self) -> dict[str, Any]:
        """``{"term": key, "params": {...}, ...}`` (JSON-ready)."""
        return {name: _jsonable(getattr(self, name)) for name in self.SERIALISED}

    @classmethod
    def from_dict(cls, data: Any, where: str):
        if not isinstance(data, dict):
            raise InvalidConfig(f"{where}: expected a term object, got {type(data).__name__}")
        unknown = sorted(set(data) - set(cls.SERIALISED))
        if unknown:
            raise NameNotFound(f"{cls.__name__} field", unknown[0], cls.SERIALISED, where)
        if "term" not in data:
            raise InvalidConfig(f"{where}: the term has no 'term' (its registry key)")
        try:
            return cls(**data)
        except NameNotFound as exc:  # name the config entry, not only the registry
            raise NameNotFound(exc.kind, exc.name, exc.choices, where) from None


@dataclass(kw_only=True)
class ObsTermCfg(_TermCfg):
    """One observation term."""

    KIND: ClassVar[str] = "observation"
    SERIALISED: ClassVar[tuple[str, ...]] = ("term", "params", "noise")
    term: str | None = None
    """Registry key of the term function (:mod:`~meshmimic_envs.envs.terms.registry`)."""
    func: Callable | None = field(default=None, compare=False, repr=False)
    """``(env, **params) -> (n,)`` array: the function ``term`` names (or give it instead of
    ``term`` when it is registered)."""
    params: dict = field(default_factory=dict)
    """Keyword arguments of ``func``."""
    noise: float = 0.0
    """Half-width of the uniform noise added in training, in the term's units (0: none)."""


@dataclass(kw_only=True)
class RewardTermCfg(_TermCfg):
    """One reward term; the env adds ``weight * func(env, **params)``."""

    KIND: ClassVar[str] = "reward"
    SERIALISED: ClassVar[tuple[str, ...]] = ("term", "weight", "params")
    term: str | None = None
    """Registry key of the term function."""
    func: Callable | None = field(default=None, compare=False, repr=False)
    """``(env, **params) -> float``: the function ``term`` names."""
    weight: float
    """Multiplier (negative for penalties)."""
    params: dict = field(default_factory=dict)
    """Keyword arguments of ``func`` (for ``..._error_exp`` terms: ``std`` in the error's units)."""


@dataclass(kw_only=True)
class TerminationTermCfg(_TermCfg):
    """One termination term."""

    KIND: ClassVar[str] = "termination"
    SERIALISED: ClassVar[tuple[str, ...]] = ("term", "params", "time_out")
    term: str | None = None
    """Registry key of the term function."""
    func: Callable | None = field(default=None, compare=False, repr=False)
    """``(env, **params) -> bool``: the function ``term`` names."""
    params: dict = field(default_factory=dict)
    """Keyword arguments of ``func`` (thresholds in m or unitless)."""
    time_out: bool = False
    """True: the term truncates (the clip ended) instead of terminating (a failure)."""


@dataclass(kw_only=True)
class RandomizationCfg:
    """Domain randomisation (BeyondMimic's events), drawn at every reset except ``push``."""

    enabled: bool = True
    """False turns all of it off (``play=True``)."""
    friction_range: tuple[float, float] = (0.3, 1.6)
    """Sliding friction coefficient of the robot's collision geoms, uniform (unitless)."""
    torso_com_offset: tuple[float, float, float] = (0.025, 0.05, 0.05)
    """Half-widths of the uniform torso centre-of-mass offset, x y z in the torso frame, m."""
    joint_offset: float = 0.01
    """Half-width of the uniform per-joint offset of the default pose (encoder calibration error),
    rad."""
    push_interval_s: tuple[float, float] = (1.0, 3.0)
    """Time between pushes, uniform, s."""
    push_lin_vel: tuple[float, float, float] = (0.5, 0.5, 0.2)
    """Half-widths of the uniform pelvis velocity change of a push, x y z world, m/s."""
    push_ang_vel: tuple[float, float, float] = (0.52, 0.52, 0.78)
    """Half-widths of the uniform pelvis angular velocity change of a push, r p y, rad/s."""


@dataclass(kw_only=True)
class SamplingCfg:
    """Reference-state initialisation: adaptive start frames and start noise (BeyondMimic)."""

    adaptive: bool = True
    """Sample start frames by failure-weighted bins (else uniformly)."""
    bin_duration_s: float = 1.0
    """Length of one sampling bin, s."""
    uniform_ratio: float = 0.1
    """Probability mass spread uniformly over the bins (unitless)."""
    kernel_size: int = 1
    """Bins before a failing bin that share its weight (exponential kernel)."""
    kernel_decay: float = 0.8
    """Decay of the kernel per bin (unitless)."""
    failure_ema: float = 0.01
    """Weight of one episode's outcome in the exponential moving average of a bin's failure rate."""
    root_pos_noise: tuple[float, float, float] = (0.05, 0.05, 0.01)
    """Half-widths of the uniform start offset of the pelvis, x y z, m."""
    root_rot_noise: tuple[float, float, float] = (0.1, 0.1, 0.2)
    """Half-widths of the uniform start rotation of the pelvis, roll pitch yaw, rad."""
    root_lin_vel_noise: tuple[float, float, float] = (0.5, 0.5, 0.2)
    """Half-widths of the uniform start pelvis velocity offset, m/s."""
    root_ang_vel_noise: tuple[float, float, float] = (0.52, 0.52, 0.78)
    """Half-widths of the uniform start pelvis angular velocity offset, rad/s."""
    joint_pos_noise: float = 0.1
    """Half-width of the uniform start joint position offset (clipped to the limits), rad."""


@dataclass(kw_only=True)
class TrackingCfg:
    """The tracking MDP of a ``MeshMimic-<Scene>-v0`` env."""

    scene: str | None = None
    """Scene name under ``datasets_root()`` (``"CB2"``); or give ``scene_dir``."""
    scene_dir: str | os.PathLike | None = None
    """Path of a scene folder; wins over ``scene``."""
    state_estimation: bool = True
    """False: the policy group has none of :data:`~meshmimic_envs.envs.contract.
    STATE_ESTIMATION_TERMS` (torso position, base linear velocity; ``-NoStateEst``). The env drops
    them from any config with this False (:func:`resolve_cfg`)."""
    play: bool = False
    """Evaluation: no observation noise, no randomisation, start at frame 0 without noise."""
    decimation: int = 4
    """Physics steps per control step (5 ms each: 200 Hz physics, 50 Hz control)."""
    history_steps: int = 5
    """Past reference frames in the policy's reference joint terms."""
    future_steps: int = 5
    """Future reference frames in the policy's reference joint terms."""
    anchor_body: str = g1.ANCHOR_BODY
    """The body the MDP is anchored to."""
    tracked_bodies: tuple[str, ...] = g1.TRACKED_BODIES
    """Bodies compared by the tracking rewards and given to the critic."""
    end_effectors: tuple[str, ...] = g1.END_EFFECTORS
    """Bodies whose height error terminates an episode."""
    allowed_contact_bodies: tuple[str, ...] = g1.FEET + g1.HANDS
    """Bodies whose contacts are not penalised."""
    action_limit: float = 5.0
    """Bound of the action space, in units of the action scale."""
    action_offset: Literal["default", "reference"] = "default"
    """What an action is relative to. ``"default"``: PD target ``q0 + scale * a`` (BeyondMimic).
    ``"reference"`` (residual): PD target ``q^ref_t + (q0 - q0_nominal) + scale * a``, so the zero
    action replays the clip; the env then records and observes the equivalent ``"default"`` action
    ``a + (q^ref_t - q0_nominal) / scale``, and the rewards, terminations and observations are the
    ``"default"`` MDP's."""
    soft_joint_limit_factor: float = 0.9
    """Fraction of each joint's range (about its middle) inside which no limit penalty applies."""
    height_scan_size: int = 11
    """Points per side of the critic's square height grid."""
    height_scan_spacing: float = 0.1
    """Spacing of the height grid, m."""
    height_raster_resolution: float = 0.02
    """Cell size of the height raster sampled once from the terrain, m."""
    height_raster_margin: float = 2.0
    """Raster margin around the terrain and the clip's footprint, m."""
    observations: dict[str, dict[str, ObsTermCfg]]
    """Groups ``policy`` and ``critic`` of observation terms, in order."""
    rewards: dict[str, RewardTermCfg]
    """Reward terms by name (``reward = sum weight * term``, not scaled by dt)."""
    terminations: dict[str, TerminationTermCfg]
    """Termination and truncation terms by name."""
    randomization: RandomizationCfg = field(default_factory=RandomizationCfg)
    """Domain randomisation."""
    sampling: SamplingCfg = field(default_factory=SamplingCfg)
    """Start-state sampling."""
    policy_noise: bool = True
    """Add each policy term's noise (off when ``play``)."""

    def __post_init__(self) -> None:
        if self.scene_dir is not None:
            self.scene_dir = os.fspath(self.scene_dir)
        if self.action_offset not in ACTION_OFFSETS:
            raise InvalidConfig(
                f"TrackingCfg.action_offset must be one of {', '.join(ACTION_OFFSETS)}, got "
                f"{self.action_offset!r}"
            )

    def to_dict(self) -> dict[str, Any]:
        """The config as JSON-ready data (terms by registry key, tuples as lists), with
        ``schema_version``; :meth:`from_dict` is its inverse."""
        out: dict[str, Any] = {"schema_version": SCHEMA_VERSION}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "observations":
                value = {g: {k: t.to_dict() for k, t in ts.items()} for g, ts in value.items()}
            elif f.name in ("rewards", "terminations"):
                value = {k: t.to_dict() for k, t in value.items()}
            out[f.name] = _jsonable(value)
        return out

    @classmethod
    def from_dict(cls, data: Any, *, where: str = "env config") -> TrackingCfg:
        """The config of :meth:`to_dict`'s output (``where`` names the source in errors).

        Raises:
            InvalidConfig: not a config object, another ``schema_version``, a missing field.
            NameNotFound: an unknown field or term key (the message lists the valid ones).
        """
        if not isinstance(data, dict):
            raise InvalidConfig(
                f"{where}: expected an env config object, got {type(data).__name__}"
            )
        data = dict(data)
        version = data.pop("schema_version", None)
        if version != SCHEMA_VERSION:
            raise InvalidConfig(
                f"{where}: env config schema_version is {version!r}, this reader knows "
                f"{SCHEMA_VERSION}"
            )
        kwargs = _fields_from_dict(
            cls, data, where, skip=("observations", "rewards", "terminations")
        )
        missing = [k for k in ("observations", "rewards", "terminations") if k not in data]
        if missing:
            raise InvalidConfig(f"{where}: env config field {missing[0]!r} missing")
        groups = data["observations"]
        kwargs["observations"] = {
            g: {
                k: ObsTermCfg.from_dict(t, f"{where}: observations.{g}.{k}")
                for k, t in _mapping(ts, f"{where}: observations.{g}").items()
            }
            for g, ts in _mapping(groups, f"{where}: observations").items()
        }
        kwargs["rewards"] = {
            k: RewardTermCfg.from_dict(t, f"{where}: rewards.{k}")
            for k, t in _mapping(data["rewards"], f"{where}: rewards").items()
        }
        kwargs["terminations"] = {
            k: TerminationTermCfg.from_dict(t, f"{where}: terminations.{k}")
            for k, t in _mapping(data["terminations"], f"{where}: terminations").items()
        }
        for name, sub in (("randomization", RandomizationCfg), ("sampling", SamplingCfg)):
            if name in kwargs:
                value = _mapping(kwargs[name], f"{where}: {name}")
                kwargs[name] = sub(**_fields_from_dict(sub, value, f"{where}: {name}"))
        return cls(**kwargs)

    def copy(self) -> TrackingCfg:
        """A deep copy (the env keeps its own)."""
        return copy.deepcopy(self)


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if hasattr(value, "item") and callable(value.item):  # NumPy scalars
        return value.item()
    return value


def _mapping(value: Any, where: str) -> dict:
    if not isinstance(value, dict):
        raise InvalidConfig(f"{where}: expected an object, got {type(value).__name__}")
    return value


def _fields_from_dict(cls: type, data: dict, where: str, skip: tuple[str, ...] = ()) -> dict:
    """The keyword arguments of ``cls`` in ``data`` (lists back to tuples where the field's
    default is a tuple); an unknown key raises :class:`NameNotFound` listing the fields."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    out = {}
    for name, value in data.items():
        if name not in fields:
            raise NameNotFound(f"{cls.__name__} field", name, list(fields), where)
        if name in skip:
            continue
        f = fields[name]
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        if isinstance(default, tuple) and isinstance(value, list):
            value = tuple(value)
        out[name] = value
    return out
