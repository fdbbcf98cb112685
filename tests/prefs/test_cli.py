"""`gendrive prefs generate | pairs | judge | info` from the command line: results and settings written next to
the store, figures printed, bad input refused with a message."""

from __future__ import annotations

import json

import pytest
import typer
from typer.testing import CliRunner

from gendrive.cli.main import app
from gendrive.cli.prefs import parse_steps


@pytest.fixture(autouse=True)
def no_built_benchmarks(tmp_path, monkeypatch):
    monkeypatch.setenv("GENDRIVE_BENCH_DIR", str(tmp_path / "no-benchmarks"))


def run(*args: str):
    return CliRunner().invoke(app, list(args), catch_exceptions=False)


def text(result) -> str:
    """The output with the console's line breaks undone."""
    return " ".join(result.output.split())


def test_the_commands_build_and_describe_a_store(prefs_cache, calm_checkpoint, tmp_path):
    store = str(tmp_path / "store")
    common = ("--cache", str(prefs_cache), "--split", "val", "--checkpoint", str(calm_checkpoint), "--out", store)
    result = run("prefs", "generate", *common, "--clusters", "4", "--scenes", "2", "--iterations", "1", "-j", "1")
    assert result.exit_code == 0, result.output
    assert "endpoint_error_mean" in result.output and "anchor_spread" in result.output
    saved = json.loads((tmp_path / "store" / "generate.json").read_text())
    assert saved["settings"]["guidance"] == {"scale": 1.0, "iterations": 1, "steps": None}
    assert saved["summary"]["done"] == 2 and saved["settings"]["anchors"]["k"] == 4
    result = run("prefs", "generate", *common, "--scenes", "2", "--iterations", "1", "-j", "1")
    assert "using the store's anchors" in result.output and result.exit_code == 0
    assert run("prefs", "pairs", store, "--pairs", "4", "--min-discrepancy", "0", "-j", "1").exit_code == 0
    for judge in ("rules", "pdm"):
        result = run("prefs", "judge", store, "--judge", judge, "-j", "1")
        assert result.exit_code == 0 and f"{judge}/auto:" in result.output, result.output
    result = run("prefs", "info", store)
    assert result.exit_code == 0 and "pairs per filter step" in result.output and "agreement" in result.output
    info = json.loads(run("prefs", "info", store, "--json").output)
    assert info["scenes"] == 2 and info["pairs"] == 8 and set(info["labels"]) == {"rules/auto", "pdm/auto"}


def test_bad_input_is_refused_with_a_message(prefs_cache, calm_checkpoint, tmp_path):
    result = run("prefs", "info", str(tmp_path))
    assert result.exit_code == 1 and "no preference store here" in text(result)
    result = CliRunner().invoke(
        app,
        [
            *("prefs", "generate", "--cache", str(prefs_cache), "--split", "test"),
            *("--checkpoint", str(calm_checkpoint), "--out", str(tmp_path / "s"), "--clusters", "4"),
        ],
    )
    assert result.exit_code == 1 and "no split 'test'" in text(result)
    empty = tmp_path / "not-a-cache"
    empty.mkdir()
    result = run(
        *("prefs", "generate", "--cache", str(empty), "--split", "val", "--checkpoint", str(calm_checkpoint)),
        *("--out", str(tmp_path / "s2")),
    )
    assert result.exit_code == 1 and f"{empty}: no manifest.json" in text(result)


def test_guide_steps_parse():
    assert parse_steps("all") is None
    assert parse_steps("4-2") == (4, 3, 2)
    assert parse_steps("10,8,6") == (10, 8, 6)
    with pytest.raises(typer.BadParameter):
        parse_steps("ten")
    with pytest.raises(typer.BadParameter):
        parse_steps("0-3")
