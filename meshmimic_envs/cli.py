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
import warnings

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
            print(f"{_one_line(text[-1])} (see --help)", file=sys.stderr)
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

    from meshmimic_envs.errors import MeshMimicError

    argv = list(sys.argv[1:] if argv is None else argv)
    argv, debug = _split_debug(argv)
    debug = debug or os.environ.get(DEBUG_ENV, "") not in ("", "0")
    parser = build_parser()
    parser.add_argument(
        "--debug", action="store_true", help="show full tracebacks (also MESHMIMIC_DEBUG=1)"
    )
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
