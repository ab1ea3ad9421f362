"""meshmimic: one command line over the pipeline's stages.

Each concept owns its sub-commands in a ``cli.py`` of its own (``meshmimic_envs/<package>/cli.py``
with a ``register(subparsers)`` function). :data:`COMMANDS` names, for each command, the module
that registers it and its one-line help, so that ``meshmimic --help`` and the parser of one command
import nothing but that command's module (a stage's imports, torch or trimesh, cost seconds).
Adding a stage adds a line to :data:`COMMANDS` (or its module to :data:`COMMAND_MODULES`, which
is imported at every start).
Every command that writes results also writes its resolved configuration as JSON beside them.
"""

from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS: dict[str, tuple[str, str]] = {
    "assets": (
        "meshmimic_envs.assets_cli",
        "fetch third-party assets (G1 model, climbing mocap) into the cache",
    ),
    "clip": ("meshmimic_envs.clips.cli", "inspect and convert reference clips (.npz)"),
    "terrain": (
        "meshmimic_envs.terrain.cli",
        "fit terrain primitives to point clouds; inspect terrain files",
    ),
    "retarget": (
        "meshmimic_envs.retarget.cli",
        "retarget a human motion onto the G1 on a terrain (interaction mesh + SQP)",
    ),
    "capture": ("meshmimic_envs.capture.cli", "capture bundles (synthetic monocular captures)"),
    "reconstruct": (
        "meshmimic_envs.reconstruct.cli",
        "metric human motion and terrain from a capture bundle",
    ),
    "build-scene": (
        "meshmimic_envs.scenes.cli",
        "build scenes (motion -> terrain -> retarget -> clip) into datasets/",
    ),
    "train": ("meshmimic_envs.train.cli", "train a tracking policy (SB3) on a scene"),
    "pretrain": (
        "meshmimic_envs.train.cli",
        "generic tracker on all scenes, then a fine-tune per scene",
    ),
    "eval": ("meshmimic_envs.train.cli", "evaluate a trained run (randomisation off)"),
    "drop-state-est": (
        "meshmimic_envs.train.cli",
        "an --init folder for a -NoStateEst fine-tune of a state-estimation PPO run",
    ),
    "bench": (
        "meshmimic_envs.train.cli",
        "RL benchmark: algorithms x scenes x seeds, one job per trial",
    ),
    "export-policy": (
        "meshmimic_envs.deploy.cli",
        "export a trained actor (SB3 checkpoint) or a reference replay as an ONNX policy bundle",
    ),
    "deploy": (
        "meshmimic_envs.deploy.cli",
        "run a policy bundle on the sim2sim simulator or a Unitree G1 over DDS",
    ),
    "export": (
        "meshmimic_envs.export.cli",
        "write LeRobot v3.0 datasets (rollouts, reference clips) without the hub",
    ),
    "view": (
        "meshmimic_envs.view.cli",
        "see a scene, its clip and policy rollouts in the browser (needs the [view] extra)",
    ),
    "demo": (
        "meshmimic_envs.demo",
        "roll out the trained Walk1 policy with its reference ghost; picture a climb; mp4s",
    ),
}
"""Command name -> (module with ``register(subparsers)``, help line). Only the chosen command's
module is imported; a module registers all of its commands (``train`` and ``eval`` alike)."""

COMMAND_MODULES: tuple[str, ...] = ()
"""Further command modules, imported at every start (prefer a :data:`COMMANDS` line)."""


class _CommandParser(argparse.ArgumentParser):
    """A sub-command's parser: an unknown flag is reported with this command's usage (the
    top-level parser would print its own)."""

    def parse_known_args(self, args=None, namespace=None):
        namespace, extras = super().parse_known_args(args, namespace)
        if extras:
            self.error(f"unrecognized arguments: {' '.join(extras)}")
        return namespace, extras


def _register(module_name: str, sub) -> None:
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name is not None and module_name.startswith(exc.name):
            return  # that stage is not built yet
        raise
    module.register(sub)


def _chosen_command(argv: list[str]) -> str | None:
    """The command word of ``argv``: its first argument that is not an option."""
    return next((a for a in argv if not a.startswith("-")), None)


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The ``meshmimic`` parser, with the full parser of the command named in ``argv`` (default
    ``sys.argv[1:]``) and a one-line placeholder for every other command.

    ``build_parser([])`` imports no stage; ``build_parser(["train"])`` imports
    ``meshmimic_envs.train.cli`` only."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = argparse.ArgumentParser(prog="meshmimic", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_CommandParser)
    chosen = _chosen_command(argv)
    for name in COMMAND_MODULES:
        _register(name, sub)
    if chosen in COMMANDS and chosen not in sub.choices:
        _register(COMMANDS[chosen][0], sub)
    for name, (_module, help_line) in COMMANDS.items():
        if name not in sub.choices:  # a placeholder: its options are read when it is chosen
            sub.add_parser(name, help=help_line, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    from meshmimic_envs.errors import MeshMimicError

    parser = build_parser(argv)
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
