"""``meshmimic``: one command line over the pipeline's stages.

Each concept owns its sub-commands in a ``cli.py`` of its own (``meshmimic_envs/<package>/cli.py``
with a ``register(subparsers)`` function), so adding a stage never edits a shared file beyond
:data:`COMMAND_MODULES`.
Every command that writes results also writes its resolved configuration as JSON beside them.
"""

from __future__ import annotations

import argparse
import importlib
import sys

COMMAND_MODULES = (
    "meshmimic_envs.assets_cli",
    "meshmimic_envs.clips.cli",
    "meshmimic_envs.terrain.cli",
    "meshmimic_envs.retarget.cli",
    "meshmimic_envs.capture.cli",
    "meshmimic_envs.reconstruct.cli",
    "meshmimic_envs.scenes.cli",
    "meshmimic_envs.train.cli",
    "meshmimic_envs.deploy.cli",
    "meshmimic_envs.export.cli",
    "meshmimic_envs.demo",
    "meshmimic_envs.view.cli",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="meshmimic", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name is not None and name.startswith(exc.name):
                continue  # that stage is not built yet
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from meshmimic_envs.errors import MeshMimicError

    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except MeshMimicError as exc:
        print(f"meshmimic {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
