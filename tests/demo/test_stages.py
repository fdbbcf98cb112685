import json

import pytest
from rich.console import Console

from gendrive.demo.stages import NothingToDoError, Stage, StageRunner


def counting_stage(name, out, calls, settings=None, inputs=()):
    """A stage writing one file and counting its runs."""

    def run(progress):
        calls.append(name)
        progress(1, 1)
        out.write_text(name)
        return f"wrote {out.name}"

    return Stage(name, f"write {out.name}", run, settings or {}, (out,), inputs)


def run_all(root, stages, force=False):
    runner = StageRunner(root, force=force, console=Console(quiet=True))
    planned = runner.plan(stages)
    return planned, [runner.run(s, i, len(planned)) for i, (s, _) in enumerate(planned, 1)]


def test_finished_stages_are_reused_with_their_recorded_timing(tmp_path):
    calls = []
    stages = [
        counting_stage("a", tmp_path / "a.txt", calls),
        counting_stage("b", tmp_path / "b.txt", calls, inputs=("a",)),
    ]
    _, first = run_all(tmp_path, stages)
    planned, second = run_all(tmp_path, stages)
    assert calls == ["a", "b"] and [reuse for _, reuse in planned] == [True, True]
    assert [t.reused for t in first] == [False, False] and [t.reused for t in second] == [True, True]
    assert second[0].seconds == first[0].seconds and second[1].detail == "wrote b.txt"
    assert len(first[0].load_average) == 2 and second[0].load_average == first[0].load_average


def test_changed_settings_rerun_the_stage_and_the_stages_reading_it(tmp_path):
    calls = []
    a, c = tmp_path / "a.txt", tmp_path / "c.txt"
    run_all(tmp_path, [counting_stage("a", a, calls, {"n": 1}), counting_stage("c", c, calls, inputs=("a",))])
    c.write_text("stale")
    run_all(tmp_path, [counting_stage("a", a, calls, {"n": 2}), counting_stage("c", c, calls, inputs=("a",))])
    assert calls == ["a", "c", "a", "c"] and c.read_text() == "c"


def test_force_and_missing_outputs_rerun(tmp_path):
    calls = []
    stages = [counting_stage("a", tmp_path / "a.txt", calls)]
    run_all(tmp_path, stages)
    run_all(tmp_path, stages, force=True)
    (tmp_path / "a.txt").unlink()
    run_all(tmp_path, stages)
    assert calls == ["a", "a", "a"]


def test_an_interrupted_stage_is_run_again_without_deleting_its_partial_output(tmp_path):
    partial = tmp_path / "part"
    partial.mkdir()
    (partial / "done-1").write_text("x")
    calls = []

    def crash(progress):
        raise KeyboardInterrupt

    def resume(progress):
        calls.append(sorted(p.name for p in partial.iterdir()))
        return "resumed"

    with pytest.raises(KeyboardInterrupt):
        run_all(tmp_path, [Stage("s", "work", crash, {"k": 1}, (partial,))])
    assert json.loads((tmp_path / "stages" / "s.json").read_text())["finished"] is False
    run_all(tmp_path, [Stage("s", "work", resume, {"k": 1}, (partial,))])
    assert calls == [["done-1"]]


def test_a_stage_reading_a_later_stage_is_an_error(tmp_path):
    runner = StageRunner(tmp_path, console=Console(quiet=True))
    with pytest.raises(ValueError, match="have not run before it"):
        runner.plan([Stage("x", "x", lambda p: "", inputs=("y",))])


def test_a_skipped_stage_skips_the_stages_reading_it_and_the_rest_goes_on(tmp_path):
    calls = []

    def nothing_to_do(progress):
        calls.append("evaluator")
        raise NothingToDoError("no decided pair")

    stages = [
        counting_stage("a", tmp_path / "a.txt", calls),
        Stage("evaluator", "train", nothing_to_do, {}, (tmp_path / "evaluator",), ("a",)),
        counting_stage("uses", tmp_path / "uses.txt", calls, inputs=("evaluator",)),
        counting_stage("uses-uses", tmp_path / "uses-uses.txt", calls, inputs=("uses", "a")),
        counting_stage("other", tmp_path / "other.txt", calls, inputs=("a",)),
    ]
    (tmp_path / "uses.txt").write_text("from an earlier run with other inputs")
    _, first = run_all(tmp_path, stages)
    assert calls == ["a", "evaluator", "other"]
    assert [t.skipped for t in first] == [False, True, True, True, False]
    assert first[1].detail == "skipped: no decided pair"
    assert first[2].detail == "skipped: it reads evaluator, no decided pair"
    assert first[3].detail == "skipped: it reads uses, no decided pair"
    assert not (tmp_path / "uses.txt").exists() and (tmp_path / "other.txt").exists()
    # the skipped stage left no output, so a rerun asks it again; its readers stay skipped
    _, second = run_all(tmp_path, stages)
    assert calls == ["a", "evaluator", "other", "evaluator"]
    assert [t.skipped for t in second] == [False, True, True, True, False]


def test_a_reused_skipped_stage_still_skips_its_readers(tmp_path):
    calls = []
    out = tmp_path / "evaluator"

    def skip_after_writing(progress):
        calls.append("evaluator")
        out.write_text("partial")
        raise NothingToDoError("too few pairs")

    stages = [
        Stage("evaluator", "train", skip_after_writing, {}, (out,)),
        counting_stage("uses", tmp_path / "uses.txt", calls, inputs=("evaluator",)),
    ]
    run_all(tmp_path, stages)
    planned, second = run_all(tmp_path, stages)
    assert calls == ["evaluator"] and planned[0][1] is True
    assert second[0].reused and second[0].skipped and second[1].skipped
    assert second[1].detail == "skipped: it reads evaluator, too few pairs"
