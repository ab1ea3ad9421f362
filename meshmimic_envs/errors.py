"""The exception hierarchy of meshmimic-envs.

Every error raised on bad input derives from :class:`MeshMimicError`. Messages name the file, the
field and, where there is a fixed set, the valid choices, so that a user can fix the input without
reading our code.
"""

from __future__ import annotations

from collections.abc import Iterable


class MeshMimicError(Exception):
    """Root of every error this package raises on bad input or unavailable data."""


class AssetUnavailable(MeshMimicError):
    """A third-party asset (wheel, model, mocap) could not be fetched, verified or found."""


class NameNotFound(MeshMimicError, KeyError):
    """An unknown name (joint, body, scene, asset, term); the message lists the valid choices."""

    def __init__(self, kind: str, name: object, choices: Iterable[object] = (), where: str = ""):
        choices = list(choices)
        shown = ", ".join(map(str, choices[:60])) + (" ..." if len(choices) > 60 else "")
        loc = f" in {where}" if where else ""
        msg = f"unknown {kind} {name!r}{loc}"
        if choices:
            msg += f"; valid choices: {shown}"
        super().__init__(msg)
        self.kind, self.name, self.choices = kind, name, choices

    def __str__(self) -> str:  # KeyError would quote the message otherwise
        return str(self.args[0])


class InvalidMotion(MeshMimicError):
    """A human motion (file or array) has the wrong shape, non-finite values or a bad frame rate."""


class InvalidClip(MeshMimicError):
    """A reference clip fails validation: shapes, finite values, unit quaternions, limits, fps."""


class InvalidTerrain(MeshMimicError):
    """A terrain input is empty, degenerate, non-finite, non-watertight or in an unknown format."""


class InvalidCapture(MeshMimicError):
    """A capture bundle is malformed: a field is missing or has the wrong shape or dtype."""


class RetargetFailed(MeshMimicError):
    """The retargeting solver failed (an infeasible QP); the message names the frame and
    constraints."""


class InvalidBundle(MeshMimicError):
    """A policy bundle is missing files or its metadata does not match the robot."""


class InvalidDataset(MeshMimicError):
    """A LeRobot dataset on disk is missing files or is inconsistent."""


class InvalidConfig(MeshMimicError):
    """A configuration value is out of range or of the wrong kind."""


class InvalidOutput(MeshMimicError):
    """An output path cannot be written as asked: a folder where a file is expected (or the
    reverse), a parent that is a file, or no permission."""


class InvalidAction(MeshMimicError, ValueError):
    """An env action of the wrong shape or dtype, or with non-finite values; the env is unchanged
    and stays usable."""
