"""Every command and command group of `gendrive` has --help with examples."""

import pytest
import typer
from typer.testing import CliRunner

from gendrive.cli.main import app


def _command_paths(group, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    paths = [prefix]
    for name, command in group.commands.items():
        if hasattr(command, "commands"):  # a group
            paths += _command_paths(command, (*prefix, name))
        else:
            paths.append((*prefix, name))
    return paths


COMMANDS = _command_paths(typer.main.get_command(app))


def test_the_commands_we_ship_are_all_found():
    assert {("demo",), ("eval",), ("render",), ("data", "convert"), ("train", "base")} <= set(COMMANDS)


@pytest.mark.parametrize("path", COMMANDS, ids=lambda p: " ".join(p) or "gendrive")
def test_help_has_examples(path):
    result = CliRunner().invoke(app, [*path, "--help"])
    assert result.exit_code == 0, result.output
    assert "Examples" in result.output and "gendrive" in result.output.split("Examples", 1)[1]
