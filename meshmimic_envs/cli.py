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
import warnings

from meshmimic_envs.errors import MeshMimicError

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
    "eval": (
        "meshmimic_envs.train.cli",
        "evaluate a trained run or a policy bundle (randomisation off)",
    ),
    "drop-state-est": (
        "meshmimic_envs.train.cli",
        "an --init folder for a -NoStateEst fine-tune of a state-estimation PPO run",
    ),
    "add-state-est": (
        "meshmimic_envs.train.cli",
        "an --init folder for a state-estimation fine-tune of a -NoStateEst PPO run",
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
    importlib.import_module(module_name).register(sub)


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


DEBUG_ENV = "MESHMIMIC_DEBUG"
"""Set to 1 for the same effect as ``--debug`` (full tracebacks)."""


def _split_debug(argv: list[str]) -> tuple[list[str], bool]:
    """``--debug`` may stand anywhere before ``--``; it is removed before the sub-parsers run."""
    if "--" in argv:
        cut = argv.index("--")
        head, tail = argv[:cut], argv[cut:]
    else:
        head, tail = argv, []
    debug = "--debug" in head
    return [a for a in head if a != "--debug"] + tail, debug


def _replay(caught: list) -> None:
    seen = set()
    for w in caught:
        key = (str(w.message), w.category, w.filename, w.lineno)
        if key not in seen:
            seen.add(key)
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _parse(parser: argparse.ArgumentParser, argv: list[str]) -> argparse.Namespace:
    """``parser.parse_args`` whose usage errors print one line (``meshmimic clip resample: error:
    argument --fps: ...``) instead of the usage block; ``--help`` is unchanged."""
    import contextlib
    import io

    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            return parser.parse_args(argv)
    except SystemExit as exc:
        text = err.getvalue().strip().splitlines()
        if exc.code not in (0, None) and text:
            prog = text[-1].split(": error:")[0] if ": error:" in text[-1] else "meshmimic"
            print(f"{_one_line(text[-1])} (see `{prog} --help`)", file=sys.stderr)
        elif text:
            print("\n".join(text), file=sys.stderr)
        raise


def main(argv: list[str] | None = None) -> int:
    """Run one ``meshmimic`` command; returns its exit code.

    Exit codes: 0 success; 2 bad input (any :class:`~meshmimic_envs.errors.MeshMimicError`, a usage
    error, or an input the loaders could not read), printed as one line
    ``meshmimic <command>: error: ...`` on stderr; 1 an unexpected internal error (one line that
    says so and how to see the traceback); 130 interrupted (Ctrl-C). ``--debug`` (or
    ``MESHMIMIC_DEBUG=1``) prints the full traceback instead of the one line.
    """
    import os

    argv = list(sys.argv[1:] if argv is None else argv)
    argv, debug = _split_debug(argv)
    debug = debug or os.environ.get(DEBUG_ENV, "") not in ("", "0")
    parser = build_parser(argv)
    try:
        parser.add_argument(
            "--debug", action="store_true", help="show full tracebacks (also MESHMIMIC_DEBUG=1)"
        )
    except argparse.ArgumentError:
        pass  # the parser has it already
    try:
        args = _parse(parser, argv)
    except (OSError, ValueError) as exc:  # a type check that met an unreadable path
        if debug:
            raise
        print(f"meshmimic: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    name = " ".join(
        str(v)
        for k, v in vars(args).items()
        if (k == "command" or k.endswith("_command")) and isinstance(v, str)
    )
    if debug:
        return int(args.func(args) or 0)
    try:
        with warnings.catch_warnings(record=True) as caught:
            # a failed command reports its one line without the warnings of the work it abandoned;
            # a successful one shows them afterwards (each once)
            code = int(args.func(args) or 0)
        _replay(caught)
        return code
    except MeshMimicError as exc:
        print(f"meshmimic {name}: error: {_one_line(exc)}", file=sys.stderr)
        return int(getattr(exc, "exit_code", 2))
    except KeyboardInterrupt:
        print(f"meshmimic {name}: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:  # a path that cannot be read or written: name too long, disk full, ...
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"meshmimic {name}: error: {where}{_one_line(exc.strerror or exc)}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001  an unexpected error still gets one line
        print(
            f"meshmimic {name}: internal error: {type(exc).__name__}: {_one_line(exc)} "
            f"(rerun with --debug for the traceback)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
