"""Term registry: the names a serialisable config uses for the term functions.

A :class:`~meshmimic_envs.envs.config.TrackingCfg` names each observation, reward and termination
term by a key of this registry (``{"term": "body_pos_error_exp", "params": {"std": 0.3}}``), so a
config is plain data that goes to JSON and back. The built-in keys are the function names of
:mod:`.observations`, :mod:`.rewards` and :mod:`.terminations` (every public function there whose
first argument is ``env``); :func:`register` adds a user's own term under a new key.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from types import ModuleType
from typing import Literal

from meshmimic_envs.envs.terms import observations, rewards, terminations
from meshmimic_envs.errors import InvalidConfig, NameNotFound

Kind = Literal["observation", "reward", "termination"]
KINDS: tuple[str, ...] = ("observation", "reward", "termination")


def _terms_of(module: ModuleType) -> dict[str, Callable]:
    """The public functions defined in ``module`` whose first parameter is ``env``."""
    out = {}
    for name, func in vars(module).items():
        if name.startswith("_") or not inspect.isfunction(func):
            continue
        if func.__module__ != module.__name__:
            continue
        params = list(inspect.signature(func).parameters)
        if params and params[0] == "env":
            out[name] = func
    return out


_REGISTRY: dict[str, dict[str, Callable]] = {
    "observation": _terms_of(observations),
    "reward": _terms_of(rewards),
    "termination": _terms_of(terminations),
}


def _check_kind(kind: str) -> dict[str, Callable]:
    if kind not in _REGISTRY:
        raise NameNotFound("term kind", kind, KINDS, "the term registry")
    return _REGISTRY[kind]


def names(kind: Kind) -> tuple[str, ...]:
    """The registered keys of one kind of term, in registration order."""
    return tuple(_check_kind(kind))


def get(kind: Kind, name: str) -> Callable:
    """The function registered as ``name``; :class:`NameNotFound` lists the valid keys."""
    table = _check_kind(kind)
    try:
        return table[name]
    except (KeyError, TypeError):
        raise NameNotFound(f"{kind} term", name, table, "the term registry") from None


def name_of(kind: Kind, func: Callable) -> str:
    """The key under which ``func`` is registered (the inverse of :func:`get`).

    Raises:
        InvalidConfig: ``func`` is not registered (a config must name its terms to be written
            down; register it first).
    """
    for name, registered in _check_kind(kind).items():
        if registered is func:
            return name
    label = getattr(func, "__qualname__", repr(func))
    raise InvalidConfig(
        f"{kind} term function {label} is not in the term registry: register it with "
        f"meshmimic_envs.envs.terms.registry.register({kind!r}, 'my_name', func) and name it "
        f"by that key"
    )


def register(kind: Kind, name: str, func: Callable, *, replace: bool = False) -> None:
    """Add ``func`` (``(env, **params) -> value``) under ``name``; ``replace`` allows a new
    function for an existing key.

    Raises:
        InvalidConfig: ``name`` is taken (and not ``replace``) or ``func`` is not callable.
    """
    table = _check_kind(kind)
    if not callable(func):
        raise InvalidConfig(f"register({kind!r}, {name!r}, ...): {func!r} is not callable")
    if name in table and table[name] is not func and not replace:
        raise InvalidConfig(
            f"{kind} term {name!r} is already registered (pass replace=True to override it)"
        )
    table[name] = func


__all__ = ["KINDS", "get", "name_of", "names", "register"]
