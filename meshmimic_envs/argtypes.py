"""Checked ``argparse`` types: every number and path a command takes is validated where it is
parsed, so that a bad value is reported as one line naming the option and the valid range
(``argument --fps: must be a finite number in (0, 1000], got 'inf'``) before any work starts.

Standard library only: the command-line parser imports this module on every ``meshmimic`` call.
"""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Callable
from pathlib import Path

from meshmimic_envs.errors import InvalidConfig

NAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.]*$")
"""A scene or run name: letters, digits, ``_`` and ``.``, starting with a letter or digit; it must
fit into a Gymnasium id ``MeshMimic-<name>-v0`` (no ``-``, which Gymnasium reads as the version
separator, no path separators, no ``..``)."""


def _interval(low, high, low_open: bool, high_open: bool) -> str:
    lo = "-inf" if low is None else f"{low:g}" if isinstance(low, float) else str(low)
    hi = "inf" if high is None else f"{high:g}" if isinstance(high, float) else str(high)
    left = "(" if low_open or low is None else "["
    right = ")" if high_open or high is None else "]"
    return f"{left}{lo}, {hi}{right}"


def number(
    kind: type = float,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
) -> Callable[[str], float | int]:
    """An argparse type: a finite ``kind`` (int or float) in ``[low, high]`` (open ends with
    ``low_open`` / ``high_open``)."""
    span = _interval(low, high, low_open, high_open)
    what = "an integer" if kind is int else "a finite number"

    def parse(text: str):
        try:
            value = float(text) if kind is float else _integer(text)
        except (TypeError, ValueError, OverflowError):
            raise argparse.ArgumentTypeError(f"must be {what} in {span}, got {text!r}") from None
        if kind is float and not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be {what} in {span}, got {text!r}")
        bad = (low is not None and (value <= low if low_open else value < low)) or (
            high is not None and (value >= high if high_open else value > high)
        )
        if bad:
            raise argparse.ArgumentTypeError(f"must be {what} in {span}, got {text!r}")
        return value

    parse.__name__ = kind.__name__  # argparse names the type in "invalid <name> value"
    return parse


def _integer(text: str) -> int:
    """``"12"``, ``"1e6"`` or ``"2048.0"`` -> int; a fraction or a non-number raises ValueError."""
    try:
        return int(text, 10)
    except ValueError:
        value = float(text)
        if not math.isfinite(value) or value != int(value):
            raise
        return int(value)


def positive_int(high: int | None = None) -> Callable[[str], int]:
    """An integer >= 1 (and <= ``high``)."""
    return number(int, low=1, high=high)


def nonneg_int(high: int | None = None) -> Callable[[str], int]:
    """An integer >= 0 (and <= ``high``)."""
    return number(int, low=0, high=high)


SEED = number(int, low=0, high=2**32 - 1)
"""A random seed: numpy accepts 0 <= seed < 2**32."""


def name(kind: str = "name") -> Callable[[str], str]:
    """An argparse type for a scene/run name (see :data:`NAME_PATTERN`)."""

    def parse(text: str) -> str:
        check_name(text, kind, error=argparse.ArgumentTypeError)
        return text

    parse.__name__ = kind
    return parse


def check_name(text: str, kind: str = "name", *, error: type[Exception] | None = None) -> str:
    """Raise (``error``, default :class:`~meshmimic_envs.errors.InvalidConfig`) unless ``text`` is a
    valid name: see :data:`NAME_PATTERN`."""
    if error is None:
        error = InvalidConfig
    if not isinstance(text, str) or not NAME_PATTERN.match(text) or ".." in text or len(text) > 64:
        raise error(
            f"{kind} {text!r} is not valid: use 1-64 letters, digits, '_' or '.', starting with "
            "a letter or digit (no '/', '-', '..' or spaces; it becomes the env id "
            "MeshMimic-<name>-v0)"
        )
    return text


def out_path(*, file: bool = True) -> Callable[[str], Path]:
    """An output path: a file path must not be an existing folder (``file=True``); a folder path
    must not be an existing file."""

    def parse(text: str) -> Path:
        if not text:
            raise argparse.ArgumentTypeError("must be a path, got ''")
        path = Path(text)
        try:
            is_dir, exists = path.is_dir(), path.exists()
        except OSError as exc:  # a name too long, a loop of links
            raise argparse.ArgumentTypeError(f"{text}: {exc.strerror or exc}") from None
        if len(path.name.encode()) > 255:
            raise argparse.ArgumentTypeError(f"{text}: file name longer than 255 bytes")
        if file and (is_dir or text.endswith(("/", "\\"))):
            raise argparse.ArgumentTypeError(f"{text} is a folder; give a file path")
        if not file and exists and not is_dir:
            raise argparse.ArgumentTypeError(f"{text} is a file; give a folder path")
        return path

    parse.__name__ = "path"
    return parse
