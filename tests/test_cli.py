"""The ddtune console script: version, command list, and the refusal of commands still to come."""

import json
import subprocess
import sys

import pytest

from flows import cli


def test_version_flag(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"ddtune {cli.version()}"


def test_lists_planned_commands(capsys):
    assert cli.main([]) == 0
    out = capsys.readouterr().out
    for name in ("ingest", "tune", "gains", "sql", "export", "demo"):
        assert f"  {name} " in out


def test_json_listing(capsys):
    assert cli.main(["--json", "commands"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["planned"]["demo"].startswith("simulate flights")


def test_planned_command_exits_2_with_a_message(capsys):
    assert cli.main(["tune", "--spec", "x.toml"]) == 2
    assert "not available yet" in capsys.readouterr().err


def test_console_script_is_installed():
    out = subprocess.run([sys.executable, "-m", "flows.cli", "--version"], capture_output=True, text=True, check=True)
    assert out.stdout.startswith("ddtune ")
