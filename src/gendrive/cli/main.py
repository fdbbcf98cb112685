"""The `gendrive` command: one typer app, with a sub-app per stage registered from its own module."""

from __future__ import annotations

import logging

import typer

from gendrive import __version__
from gendrive.cli import bench as bench_cli
from gendrive.cli import data as data_cli
from gendrive.cli import prefs as prefs_cli
from gendrive.cli import render as render_cli
from gendrive.cli import train as train_cli
from gendrive.cli.compare import compare_command
from gendrive.cli.demo import demo_command
from gendrive.cli.eval import eval_command
from gendrive.cli.table1 import table1_command

app = typer.Typer(
    name="gendrive",
    help="Gen-Drive: generate future driving scenes with diffusion, score them with a learned reward, fine-tune "
    "with DDPO, and judge plans closed-loop with nuPlan's metrics.\n\n"
    "Examples:\n\n"
    "    gendrive demo --out runs/demo   # the whole pipeline on embedded SUMO data\n\n"
    "    gendrive data info ../shared/data/womd_gpudrive_json\n\n"
    "    gendrive eval --data runs/demo/data/eval --planner pdm_closed -j 2 --out runs/eval/pdm\n\n"
    "    gendrive eval --bench sumo-300 --planner idm -j 2 --out runs/eval/idm\n\n"
    "    gendrive compare runs/eval/idm runs/eval/pdm\n\n"
    "Every command has --help with its own examples.",
    no_args_is_help=True,
    add_completion=False,
    rich_markup_mode="markdown",
    context_settings={"help_option_names": ["-h", "--help"]},
)
app.add_typer(data_cli.app, name="data")
app.add_typer(train_cli.app, name="train")
app.command("eval")(eval_command)
app.add_typer(bench_cli.app, name="bench")
app.command("compare")(compare_command)
app.command("table1")(table1_command)
app.command("render")(render_cli.render)
app.command("demo")(demo_command)
app.add_typer(prefs_cli.app, name="prefs")


def _version(value: bool) -> None:
    if value:
        typer.echo(f"gendrive {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log debug messages."),
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version."),
) -> None:
    """Gen-Drive command line. Run `gendrive COMMAND --help` for a command's options and examples."""
    logging.basicConfig(level=logging.DEBUG if verbose else logging.WARNING, format="%(levelname)s %(message)s")


if __name__ == "__main__":
    app()
