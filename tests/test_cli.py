"""The ``meshmimic`` command line: lazy stage imports, clean help, sub-command usage on errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from meshmimic_envs import cli

HEAVY = ("torch", "trimesh", "mujoco", "scipy", "stable_baselines3", "onnxruntime", "pyarrow")


def _modules_after(code: str) -> set[str]:
    out = subprocess.run(
        [sys.executable, "-c", f"{code}\nimport sys, json; print(json.dumps(sorted(sys.modules)))"],
        capture_output=True,
        text=True,
        check=True,
    )
    return set(json.loads(out.stdout.splitlines()[-1]))


def test_help_imports_no_stage():
    mods = _modules_after(
        "from meshmimic_envs import cli\n"
        "import contextlib, io\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    try:\n"
        "        cli.main(['--help'])\n"
        "    except SystemExit:\n"
        "        pass"
    )
    assert not {m for m in mods if m.split(".")[0] in HEAVY}
    assert not {m for m in mods if m.endswith(".cli") and m != "meshmimic_envs.cli"}


def test_one_command_imports_its_module_only():
    mods = _modules_after("from meshmimic_envs import cli\ncli.build_parser(['build-scene'])")
    assert "meshmimic_envs.scenes.cli" in mods
    assert "meshmimic_envs.train.cli" not in mods and "meshmimic_envs.deploy.cli" not in mods


def test_table_matches_the_modules_commands():
    """Every command a module registers is in COMMANDS with that module and the same help line."""
    import argparse
    import importlib

    for module in dict.fromkeys(m for m, _ in cli.COMMANDS.values()):
        sub = argparse.ArgumentParser().add_subparsers()
        importlib.import_module(module).register(sub)
        helps = {a.dest: a.help for a in sub._choices_actions}
        for name in sub.choices:
            assert cli.COMMANDS[name][0] == module, name
            assert cli.COMMANDS[name][1] == helps[name], name


def test_help_text_has_no_rst_markup(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    text = capsys.readouterr().out
    assert "``" not in text and ":func:" not in text and "build-scene" in text


def test_wrong_flag_prints_the_subcommand_usage(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["clip", "info", "x.npz", "--bogus"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    # the sub-command's own parser reports it (its usage, or its one-line error), not the top level
    assert "meshmimic clip info" in err and "unrecognized arguments: --bogus" in err
    assert "usage: meshmimic [-h]" not in err


def test_unknown_command_lists_all(capsys):
    with pytest.raises(SystemExit):
        cli.main(["nope"])
    err = capsys.readouterr().err
    assert "invalid choice: 'nope'" in err and "'demo'" in err
