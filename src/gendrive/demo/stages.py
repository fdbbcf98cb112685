"""Resumable, timed stages: a stage that finished with the same settings is reused, not redone.

Each stage leaves a marker `OUT/stages/<name>.json` holding its key (a hash of its settings and of the keys of the
stages it reads from), whether it finished, its outputs, and its wall-clock and CPU time. On a rerun, a finished
stage with the same key is reused (its recorded timing is kept, flagged `reused`); an unfinished one with the same
key is run again and its library resumes the partial work (SUMO runs, cache units, training checkpoints); a stage
whose key changed, or every stage under `force`, has its outputs deleted first.

A stage that finds nothing to work on raises `NothingToDoError` with the reason (the demo's scene evaluator when no
preference pair was decided): it is recorded as finished and skipped, every later stage reading it (directly or
through another skipped stage) is skipped with that reason without running (what an earlier run left in its
outputs is deleted: it was computed from other inputs), and the pipeline goes on; the reasons are in the stage
list (`StageTiming.skipped`, `detail`).
"""

from __future__ import annotations

import hashlib
import json
import os
import resource
import shutil
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

#: the start of a skipped stage's `detail`; the rest is why
SKIPPED = "skipped: "
#: A progress callback: progress(done, total or None).
ProgressFn = Callable[[int, "int | None"], None]


class DemoError(RuntimeError):
    """A stage produced nothing the next stages could use."""


class NothingToDoError(Exception):
    """A stage found nothing to work on; the message says why (module docstring)."""


@dataclass
class StageTiming:
    """What a stage cost.

    Attributes:
        stage: its name.
        description: what it does.
        seconds: wall-clock time [s].
        cpu_seconds: CPU time of this process and its finished child processes [s].
        reused: True when it was finished earlier and not redone (the times are those of that run).
        detail: a one-line result (counts, scores).
        load_average: the machine's 1-minute load average when the stage started and ended (other jobs share
            the cores: wall-clock times are only comparable at similar loads).
        skipped: it did not do its work (`NothingToDoError`, its own or that of a stage it reads); `detail` says why.
    """

    stage: str
    description: str
    seconds: float = 0.0
    cpu_seconds: float = 0.0
    reused: bool = False
    detail: str = ""
    load_average: tuple[float, float] = (0.0, 0.0)
    skipped: bool = False


@dataclass(frozen=True)
class Stage:
    """One step of a pipeline.

    Attributes:
        name: unique name (the marker's file name).
        description: what it does (the stage list).
        run: does the work, reporting progress; returns a one-line result.
        settings: what the result depends on (JSON-serialisable).
        outputs: files or folders it writes (deleted before a forced or changed rerun).
        inputs: names of the stages whose results it reads (their keys enter this one's).
        own_progress: the work shows its own progress bar (e.g. `gendrive.train.base.train`), so the runner opens
            none (rich shows one live display at a time).
    """

    name: str
    description: str
    run: Callable[[ProgressFn], str]
    settings: dict[str, Any] = field(default_factory=dict)
    outputs: tuple[Path, ...] = ()
    inputs: tuple[str, ...] = ()
    own_progress: bool = False


def _cpu_seconds() -> float:
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


class StageRunner:
    """Runs stages in order with a progress bar each (see the module docstring).

    Args:
        out: the pipeline's output folder (markers go to `out/stages/`).
        force: redo every stage.
        console: where progress and the stage list are printed.
    """

    def __init__(self, out: Path, force: bool = False, console: Console | None = None) -> None:
        self.out, self.force = Path(out), force
        self.console = console or Console()
        self.markers = self.out / "stages"
        self.keys: dict[str, str] = {}
        self.skipped: dict[str, str] = {}  # stage name -> why it was skipped, in this run

    def key(self, stage: Stage) -> str:
        """The hash of the stage's settings and of its inputs' keys."""
        missing = [name for name in stage.inputs if name not in self.keys]
        if missing:
            raise ValueError(f"stage {stage.name!r} reads stages {missing} that have not run before it")
        text = json.dumps({"settings": stage.settings, "inputs": [self.keys[n] for n in stage.inputs]}, default=str)
        return hashlib.sha1(text.encode()).hexdigest()[:16]

    def _marker(self, stage: Stage) -> dict[str, Any] | None:
        path = self.markers / f"{stage.name}.json"
        return json.loads(path.read_text()) if path.exists() else None

    def will_reuse(self, stage: Stage, key: str) -> bool:
        marker = self._marker(stage)
        return (
            not self.force
            and marker is not None
            and marker.get("key") == key
            and marker.get("finished", False)
            and all(Path(p).exists() for p in marker.get("outputs", []))
        )

    def plan(self, stages: Sequence[Stage]) -> list[tuple[Stage, bool]]:
        """(stage, will be reused) for every stage, computing the keys in order."""
        planned = []
        for stage in stages:
            key = self.key(stage)
            self.keys[stage.name] = key
            planned.append((stage, self.will_reuse(stage, key)))
        return planned

    def run(self, stage: Stage, index: int, count: int) -> StageTiming:
        """Run (or reuse) one stage whose key `plan` computed."""
        key = self.keys[stage.name]
        marker_path = self.markers / f"{stage.name}.json"
        needs = [name for name in stage.inputs if name in self.skipped]
        if needs:  # its outputs from an earlier run came from other inputs: they go
            reason = f"{SKIPPED}it reads {needs[0]}, {self.skipped[needs[0]]}"
            self.skipped[stage.name] = self.skipped[needs[0]]
            remove_outputs(stage)
            marker_path.unlink(missing_ok=True)
            self.console.print(f"[yellow][{index}/{count}] {stage.name}: {reason}[/yellow]")
            return StageTiming(stage.name, stage.description, detail=reason, skipped=True)
        if self.will_reuse(stage, key):
            recorded = self._marker(stage)["timing"]
            timing = StageTiming(**{**recorded, "load_average": tuple(recorded["load_average"]), "reused": True})
            if timing.skipped:
                self.skipped[stage.name] = timing.detail.removeprefix(SKIPPED)
            self.console.print(f"[dim][{index}/{count}] {stage.name}: reused ({timing.detail})[/dim]")
            return timing
        marker = self._marker(stage)
        if self.force or (marker is not None and marker.get("key") != key):
            remove_outputs(stage)
        self.markers.mkdir(parents=True, exist_ok=True)
        record = {"key": key, "finished": False, "outputs": [str(p) for p in stage.outputs]}
        marker_path.write_text(json.dumps(record, indent=1))
        self.console.print(f"[bold][{index}/{count}] {stage.name}[/bold]: {stage.description}")
        wall, cpu, load = time.perf_counter(), _cpu_seconds(), os.getloadavg()[0]
        skipped = False
        try:
            if stage.own_progress:
                detail = stage.run(lambda done, total: None)
            else:
                with progress_bar(stage.name, self.console) as update:
                    detail = stage.run(update)
        except NothingToDoError as why:
            detail, skipped = f"{SKIPPED}{why}", True
            self.skipped[stage.name] = str(why)
        timing = StageTiming(
            stage.name, stage.description, time.perf_counter() - wall, _cpu_seconds() - cpu, skipped=skipped
        )
        timing.detail, timing.load_average = detail, (round(load, 2), round(os.getloadavg()[0], 2))
        marker_path.write_text(json.dumps({**record, "finished": True, "timing": asdict(timing)}, indent=1))
        if skipped:
            self.console.print(f"[yellow]    {detail}[/yellow]")
        else:
            self.console.print(f"    done in {timing.seconds:.1f} s: {detail}")
        return timing


def remove_outputs(stage: Stage) -> None:
    """Delete the files and folders a stage writes."""
    for path in stage.outputs:
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()


@contextmanager
def progress_bar(description: str, console: Console) -> Iterator[ProgressFn]:
    """A rich progress bar with ETA, driven by a `progress(done, total)` callback (total None: unknown)."""
    columns = (
        TextColumn("    {task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=console) as bar:
        task = bar.add_task(description, total=None)

        def update(done: int, total: int | None) -> None:
            bar.update(task, completed=done, total=total)

        yield update
