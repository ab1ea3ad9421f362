"""When the commands show tqdm progress bars: by default on an interactive terminal, never in CI.

``MESHMIMIC_PROGRESS=1`` (or ``0``) forces them on (off) whatever the terminal; otherwise a bar is
shown when stderr (where tqdm draws) is a TTY and no ``CI`` variable is set (GitHub Actions,
GitLab and most CI services set ``CI=true``). Commands that run longer than a few seconds
(``train``, ``retarget``, ``build-scene``, ``reconstruct``, ``export``, ``demo``) take their
default from :func:`progress_default`; their ``--progress`` / ``--no-progress`` flags override it.
"""

from __future__ import annotations

import os
import sys

PROGRESS_ENV = "MESHMIMIC_PROGRESS"


def progress_default() -> bool:
    """Whether long commands draw progress bars (see the module docstring)."""
    forced = os.environ.get(PROGRESS_ENV, "").strip().lower()
    if forced in ("1", "true", "yes", "on"):
        return True
    if forced in ("0", "false", "no", "off"):
        return False
    if os.environ.get("CI", "").strip().lower() not in ("", "0", "false"):
        return False
    stream = sys.stderr
    return bool(stream is not None and hasattr(stream, "isatty") and stream.isatty())


def add_progress_flag(parser) -> None:
    """``--progress`` / ``--no-progress`` on ``parser`` (dest ``progress``, default None: use
    :func:`progress_default`)."""
    import argparse

    parser.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bars (default: on a terminal, off in CI or when piped; "
        f"${PROGRESS_ENV}=0/1 overrides)",
    )


def resolve(flag: bool | None) -> bool:
    """A ``--progress`` flag's value, or :func:`progress_default` when it was not given."""
    return progress_default() if flag is None else bool(flag)
