"""`run_demo`: the whole Gen-Drive pipeline on a fresh machine, from nothing downloaded to report.html.

Stages (each resumable, timed and reused on a rerun unless its settings changed or `force`; `gendrive.demo.stages`):

1. `synth-train`: SUMO scenarios of the training towns (`gendrive.data.synth`);
2. `synth-eval`: held-out SUMO scenarios from other towns (seed + `EVAL_SEED_OFFSET`);
3. closed-loop evaluation of the baselines on the held-out scenarios (`gendrive.sim.evaluate`, 1 Hz replanning,
   iLQR tracker as in the paper): log replay (the expert), constant velocity, IDM, PDM-Closed;
4. `cache`: training samples at the small feature sizes (`gendrive.features.cache`);
5. `train`: the small Gen-Drive model (`gendrive.train.base.train`, Eq. (3));
6. closed-loop evaluation of Gen-Drive with one sample per plan (the paper's "single") and with S samples chosen
   by the PDM score (the paper's "Multiple + PDM"), for the model trained here and for the published checkpoint
   (`DemoConfig.pretrained`, `gendrive.models.hub`), each row saying which model it is;
7. `cases`: the best and worst Gen-Drive scenarios re-simulated, one planning step recorded (`gendrive.demo.cases`);
8. the scene evaluator (`gendrive.demo.preferences`): `anchors`, `prefs-generate`, `prefs-pairs`, `prefs-judge`,
   `pair-views`, `reward`; then the "Multiple + Learned" row (S samples, the evaluator's choice);
9. `ddpo`: the model fine-tuned with DDPO (`gendrive.demo.finetune`), then its rows "fine-tuned single" and
   "fine-tuned Multiple (learned)";
10. with `DemoConfig.reactive`: the baselines and Gen-Drive single (the demo's model and the published one)
    evaluated again with reactive IDM agents (`agents="idm"`, nuPlan's CLS-R), the score table's CLS-R columns;
11. `report`: `OUT/report.html` and `OUT/scores.json` from the saved results (`gendrive.demo.report`).

Layout of OUT: `data/train`, `data/eval` (datasets), `cache/`, `train/` (the run: checkpoints, metrics.jsonl),
`eval/<planner>/` (summary.json, scenarios.csv, config.json; `<planner>_reactive/` with reactive agents),
`cases/*.npz`, `prefs/` (anchors, the preference stores, pair pictures), `reward/`, `ddpo/` (runs), `stages/*.json`
(markers), `config.json`, `timings.json`, `scores.json`, `report.html`.
"""

from __future__ import annotations

import csv
import json
import os
import platform
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import torch
from rich.console import Console
from rich.table import Table

from gendrive.data import read_scenarios
from gendrive.data.synth import SynthConfig, synthesize
from gendrive.demo.cases import pick_cases, record_case
from gendrive.demo.config import DemoConfig, DemoPaths
from gendrive.demo.finetune import ddpo_stage
from gendrive.demo.preferences import check_judge, evaluator_stages
from gendrive.demo.report import planner_results, write_demo_report
from gendrive.demo.stages import DemoError, ProgressFn, Stage, StageRunner, StageTiming
from gendrive.features.cache import CacheOptions, build_cache
from gendrive.features.spec import SMALL
from gendrive.planning.gendrive_planner import GenDrivePlanner
from gendrive.report.html import (
    REACTIVE_COLUMNS,
    TABLE1_COLUMNS,
    aggregation_cell,
    reactive_headers,
    scenarios_cell,
)
from gendrive.sim.evaluate import EvalConfig, evaluate
from gendrive.sim.metrics import AGGREGATIONS, CLS_METRICS
from gendrive.sim.table1 import BASE_SINGLE
from gendrive.train.args import TrainArgs
from gendrive.train.base import train


@dataclass(frozen=True)
class PlannerRun:
    """One row of the score table.

    Attributes:
        label: row name and folder under `eval/`.
        planner: registered planner name.
        description: what it is (shown in the report).
        learned: a Gen-Drive model plans.
        checkpoint: the learned planner's model: None for the model the demo trains, else a published checkpoint
            (`pretrained:NAME`).
        samples: generated scenes per plan of a learned planner (1: the paper's "single").
        finetuned: the model the demo fine-tuned with DDPO instead of the one it trained.
        select: the plan selection rule of a multiple-sample row ("": `DemoConfig.select`; `learned`: the scene
            evaluator the demo trained).
        agents: how the other agents move (`EvalConfig.agents`): `log` (CLS-NR) or `idm` (reactive, CLS-R).
        table1: the row of the paper's Table I it stands for (`gendrive.sim.table1.PAPER`'s labels), None for none.
    """

    label: str
    planner: str
    description: str
    learned: bool = False
    checkpoint: str | None = None
    samples: int = 1
    finetuned: bool = False
    select: str = ""
    agents: str = "log"
    table1: str | None = None

    def inputs(self) -> tuple[str, ...]:
        """The stages its evaluation reads (a fine-tune's model is the `ddpo` stage's, which reads its base)."""
        own = ("train",) if self.learned and not self.checkpoint and not self.finetuned else ()
        return (
            "synth-eval",
            *own,
            *(("ddpo",) if self.finetuned else ()),
            *(("reward",) if self.uses_evaluator else ()),
        )

    @property
    def uses_evaluator(self) -> bool:
        return self.select == "learned"


def planner_runs(config: DemoConfig) -> tuple[PlannerRun, ...]:
    """The evaluated planners: the baselines, the model the demo trains, the published checkpoint, and the rows of
    the evaluator and the fine-tune of `DemoConfig.pref_model`'s generator, each with its Table I row."""
    baselines = (
        PlannerRun(
            "log_replay",
            "log_replay",
            "the expert: replays the logged ego future (an oracle, reads the log)",
            table1="log_replay",
        ),
        PlannerRun(
            "constant_velocity",
            "constant_velocity",
            "straight on at the current speed and heading",
            table1="constant_velocity",
        ),
        PlannerRun("idm", "idm", "nuPlan's IDM planner along the route centreline", table1="idm"),
        PlannerRun(
            "pdm_closed", "pdm_closed", "PDM-Closed (tuplan_garage): 15 IDM proposals, PDM score", table1="pdm_closed"
        ),
    )
    multiple = (
        f"{config.samples} scenes generated per plan from one encoding, the ego plan chosen by the "
        f"{config.select.upper()} score (the paper's 'Multiple + PDM')"
    )
    single = "one generated scene per plan (the paper's 'single')"
    by_evaluator = (
        f"{config.samples} scenes generated per plan, the ego plan chosen by the scene evaluator trained here on "
        f"{config.judge}-judged pairs (the paper's 'Multiple + Learned')"
    )
    S = config.samples
    base_multi = "base_multi_pdm" if config.select == "pdm" else None  # Table I's multiple row chooses by PDM
    models = {"trained": ("gendrive", "Gen-Drive, the small model trained here", None)}
    if config.published:
        name = config.published
        models["published"] = ("published", f"Gen-Drive, the published checkpoint {name} (gendrive.models.hub)", name)
    learned: list[PlannerRun] = []
    for model, (prefix, who, checkpoint) in models.items():
        base = model == config.pref_model  # the rows of Table I's base generator
        learned += [
            PlannerRun(
                f"{prefix}_single",
                "gendrive",
                f"{who}, {single}",
                learned=True,
                checkpoint=checkpoint,
                table1=BASE_SINGLE if base else None,
            ),
            PlannerRun(
                f"{prefix}_multi",
                "gendrive",
                f"{who}, {multiple}",
                learned=True,
                checkpoint=checkpoint,
                samples=S,
                table1=base_multi if base else None,
            ),
        ]
    prefix, who, checkpoint = models[config.pref_model]
    tuned = f"{who}, DDPO fine-tuned here for {config.ddpo_steps} steps with the {config.ddpo_reward} reward"
    learned += [
        PlannerRun(
            f"{prefix}_multi_learned",
            "gendrive",
            f"{who}, {by_evaluator}",
            learned=True,
            checkpoint=checkpoint,
            samples=S,
            select="learned",
            table1="base_multi_learned",
        ),
        PlannerRun(
            "finetuned_single",
            "gendrive",
            f"{tuned}, {single}",
            learned=True,
            finetuned=True,
            table1="finetuned_single",
        ),
        PlannerRun(
            "finetuned_multi",
            "gendrive",
            f"{tuned}, {by_evaluator}",
            learned=True,
            samples=S,
            finetuned=True,
            select="learned",
            table1="finetuned_multi",
        ),
    ]
    return (*baselines, *learned)


#: the rows also evaluated with reactive IDM agents (CLS-R): the baselines and Gen-Drive single
REACTIVE_ROWS = ("log_replay", "constant_velocity", "idm", "pdm_closed", "gendrive_single", "published_single")


def reactive_runs(config: DemoConfig) -> dict[str, PlannerRun]:
    """Row label -> the same row with reactive IDM agents (`<label>_reactive`), for the rows of `REACTIVE_ROWS`
    the demo has; none without `config.reactive`."""
    if not config.reactive:
        return {}
    runs = (run for run in planner_runs(config) if run.label in REACTIVE_ROWS)
    return {run.label: replace(run, label=f"{run.label}_reactive", agents="idm") for run in runs}


def machine_facts() -> dict[str, Any]:
    """Platform, CPU count, load average and torch facts, recorded next to the timings."""
    return {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "load_average_1_5_15min": [round(x, 2) for x in os.getloadavg()],
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
    }


def _synth(out: Path, count: int, seed: int, config: DemoConfig) -> Callable[[ProgressFn], str]:
    def run(progress: ProgressFn) -> str:
        done = 0

        def advance(result) -> None:
            nonlocal done
            done += result.requested
            progress(done, count)

        synth = SynthConfig(scenarios_per_run=config.scenarios_per_town)
        report = synthesize(out, count, seed=seed, workers=config.workers, config=synth, on_run=advance)
        if report.written == 0:
            raise DemoError(f"SUMO synthesis wrote no scenario into {out}: {report.failures[:1]}")
        return f"{report.written} scenarios, {len(report.failures)} failed SUMO runs, {report.shortfall} short"

    return run


def _cache(paths: DemoPaths, config: DemoConfig) -> Callable[[ProgressFn], str]:
    def run(progress: ProgressFn) -> str:
        options = CacheOptions(
            config=SMALL, config_name="small", stride=config.cache_stride, val_fraction=config.val_fraction
        )
        summary = build_cache(paths.train_data, paths.cache, options, workers=config.workers, progress=progress)
        if summary.samples["train"] < config.batch_size:
            raise DemoError(f"{paths.cache}: {summary.samples['train']} training samples, fewer than one batch")
        return summary.line()

    return run


def train_args(paths: DemoPaths, config: DemoConfig) -> TrainArgs:
    """The `gendrive train base` arguments of the demo's small model."""
    return TrainArgs(
        data=str(paths.cache),
        out=str(paths.run),
        config="small",
        seed=config.seed,
        batch_size=config.batch_size,
        max_steps=config.train_steps,
        lr=config.lr,
        lr_decay=config.lr_decay,
        lr_decay_every=config.lr_decay_every,
        overrides=() if config.ego_loss_weight == 1.0 else (f"ego_loss_weight={config.ego_loss_weight}",),
        perturb=config.perturb,
        ema=config.ema,
        val_every=config.val_every,
        val_batches=config.val_batches,
        ckpt_every=max(config.val_every, 100),
    )


def _train(paths: DemoPaths, config: DemoConfig) -> Callable[[ProgressFn], str]:
    def run(progress: ProgressFn) -> str:
        metrics = train(train_args(paths, config))
        shown = ("loss", "ego_ade", "ego_fde", "ade", "fde")
        return f"{config.train_steps} steps; validation " + ", ".join(
            f"{k} {metrics[k]:.3f}" for k in shown if k in metrics
        )

    return run


def eval_config(paths: DemoPaths, config: DemoConfig, run: PlannerRun) -> EvalConfig:
    """The closed-loop evaluation of one planner: 1 Hz, iLQR (the paper's), held-out scenarios."""
    options: tuple[str, ...] = ()
    if run.learned:
        options = (f"select={run.select or config.select}", f"seed={config.seed}", f"threads={config.threads}")
        options += (f"evaluator={paths.reward}",) if run.uses_evaluator else ()
    model = run.checkpoint or str(paths.ddpo if run.finetuned else paths.run)
    return EvalConfig(
        data=str(paths.eval_data),
        planner=run.planner,
        checkpoint=model if run.learned else None,
        samples=run.samples if run.learned else None,
        options=options,
        replan_hz=1.0,
        tracker="ilqr",
        agents=run.agents,
        # after training on a GPU this process holds CUDA, which forked workers cannot use: plan in-process there
        workers=1 if run.learned and torch.cuda.is_available() else config.workers,
    )


def _evaluate(paths: DemoPaths, config: DemoConfig, run: PlannerRun) -> Callable[[ProgressFn], str]:
    def go(progress: ProgressFn) -> str:
        summary = evaluate(eval_config(paths, config, run), paths.evaluation(run.label), progress=progress)
        if summary["scenarios_scored"] == 0:
            errors = paths.evaluation(run.label) / "scenarios.csv"
            raise DemoError(f"{run.label}: no scenario could be scored; the errors are in {errors}")
        return (
            f"{summary['aggregation']} score {summary['score']:.3f}, collision {summary['collision']:.3f}, "
            f"progress {summary['progress']:.3f} on {scenarios_cell(summary)} scenarios"
        )

    return go


def _cases(paths: DemoPaths, config: DemoConfig, run: PlannerRun) -> Callable[[ProgressFn], str]:
    def go(progress: ProgressFn) -> str:
        with (paths.evaluation(run.label) / "scenarios.csv").open() as f:
            picked = pick_cases(list(csv.DictReader(f)), config.cases)
        evaluation = eval_config(paths, config, run)
        wanted = {row["scenario_id"] for _, row in picked}
        scenarios = {s.scenario_id: s for s in read_scenarios(paths.eval_data) if s.scenario_id in wanted}
        planner = GenDrivePlanner(
            checkpoint=paths.run, samples=evaluation.samples, select=config.select, seed=config.seed
        )
        paths.cases.mkdir(parents=True, exist_ok=True)
        progress(0, len(picked))
        for i, (kind, row) in enumerate(picked):
            record = record_case(
                scenarios[row["scenario_id"]], planner, evaluation.simulation(), kind, run.label, row, CLS_METRICS
            )
            record.save(paths.cases / f"{i:02d}-{kind}-{row['scenario_id']}.npz")
            progress(i + 1, len(picked))
        return f"{len(picked)} cases of {run.label}: " + ", ".join(f"{k} {r['scenario_id']}" for k, r in picked)

    return go


def build_stages(config: DemoConfig, paths: DemoPaths) -> list[Stage]:
    """The demo's stages, in order (see the module docstring)."""
    synth_settings = {"per_town": config.scenarios_per_town, "synth": SynthConfig().to_json()}
    stages = [
        Stage(
            "synth-train",
            f"synthesise {config.train_scenarios} SUMO training scenarios (seed {config.seed})",
            _synth(paths.train_data, config.train_scenarios, config.seed, config),
            {"count": config.train_scenarios, "seed": config.seed, **synth_settings},
            (paths.train_data,),
        ),
        Stage(
            "synth-eval",
            f"synthesise {config.eval_scenarios} held-out SUMO scenarios in other towns (seed {config.eval_seed})",
            _synth(paths.eval_data, config.eval_scenarios, config.eval_seed, config),
            {"count": config.eval_scenarios, "seed": config.eval_seed, **synth_settings},
            (paths.eval_data,),
        ),
    ]
    runs = planner_runs(config)
    for run in (r for r in runs if not r.learned):
        stages.append(_eval_stage(config, paths, run))
    stages += [
        Stage(
            "cache",
            f"cache training samples every {config.cache_stride} s at the small feature sizes",
            _cache(paths, config),
            {"stride": config.cache_stride, "val_fraction": config.val_fraction, "features": asdict(SMALL)},
            (paths.cache,),
            ("synth-train",),
        ),
        Stage(
            "train",
            f"train the small Gen-Drive model for {config.train_steps} steps (batch {config.batch_size})",
            _train(paths, config),
            # the demo never warm-starts (`init`): left out, so its stage key is the one of runs made without it
            {
                k: v
                for k, v in asdict(train_args(paths, config)).items()
                if k not in ("data", "out", "progress", "init")
            },
            (paths.run,),
            ("cache",),
            own_progress=True,
        ),
    ]
    base = [r for r in runs if r.learned and not r.finetuned and not r.uses_evaluator]
    stages += [_eval_stage(config, paths, run) for run in base]
    multi = next(r for r in runs if r.label == "gendrive_multi")
    stages.append(
        Stage(
            "cases",
            f"re-simulate the {config.cases} best and worst {multi.label} scenarios, record their generations",
            _cases(paths, config, multi),
            {"cases": config.cases},
            (paths.cases,),
            (f"eval-{multi.label}",),
        )
    )
    stages += evaluator_stages(config, paths)
    stages += [_eval_stage(config, paths, run) for run in runs if run.uses_evaluator and not run.finetuned]
    stages.append(ddpo_stage(config, paths))
    stages += [_eval_stage(config, paths, run) for run in runs if run.finetuned]
    stages += [_eval_stage(config, paths, run) for run in reactive_runs(config).values()]
    return stages


def _eval_stage(config: DemoConfig, paths: DemoPaths, run: PlannerRun) -> Stage:
    evaluation = eval_config(paths, config, run)
    settings = {k: v for k, v in asdict(evaluation).items() if k not in ("workers", "data", "checkpoint")}
    settings["options"] = [o for o in evaluation.options if not o.startswith("evaluator=")]  # the reward stage's key
    if run.checkpoint:  # a published model: its name is part of what the stage computed
        settings["checkpoint"] = run.checkpoint
    return Stage(
        f"eval-{run.label}",
        f"closed-loop evaluation of {run.label} on the held-out scenarios (1 Hz, iLQR, {AGGREGATIONS[run.agents]})",
        _evaluate(paths, config, run),
        settings,
        (paths.evaluation(run.label),),
        run.inputs(),
    )


def _number(summary: dict[str, Any] | None, key: str) -> str:
    return "-" if summary is None or summary.get(key) is None else f"{summary[key]:.3f}"


def score_console_table(paths: DemoPaths, config: DemoConfig) -> Table:
    """The printed score table: the report's rows (`planner_results`) with scenarios, CLS-NR score, collision and
    progress and, where any row has a reactive run, its CLS-R score and collision ("-" for the rows without one)
    and each row's aggregations."""
    results = planner_results(paths)
    reactive = reactive_headers(results)
    table = Table(title=f"closed-loop scores on {config.eval_scenarios} held-out scenarios")
    for column in ("planner", "scenarios", *TABLE1_COLUMNS, *reactive):
        table.add_column(column, overflow="fold")  # narrow terminals: wrapped, never cut
    for p in results:
        cells = [p.label, scenarios_cell(p.summary), *(_number(p.summary, k) for k in TABLE1_COLUMNS)]
        if reactive:
            cells += [*(_number(p.reactive, k) for k in REACTIVE_COLUMNS), aggregation_cell(p)]
        table.add_row(*cells)
    return table


def run_demo(config: DemoConfig, command: str = "gendrive demo", console: Console | None = None) -> dict[str, Any]:
    """Run (or resume) the demo; returns what `OUT/timings.json` holds.

    Args:
        config: the settings.
        command: the command line, shown in the report.
        console: where progress goes (a new rich Console by default).
    """
    console = console or Console()
    torch.set_num_threads(config.threads)  # on 2 busy cores one thread trains fastest (measured; see DemoConfig)
    started, machine = time.perf_counter(), machine_facts()
    paths = DemoPaths(Path(config.out))
    check_judge(config, paths)
    paths.out.mkdir(parents=True, exist_ok=True)
    reactive = reactive_runs(config)
    rows = [
        {
            "label": r.label,
            "description": r.description,
            "reactive": reactive[r.label].label if r.label in reactive else None,
            "table1": r.table1,
        }
        for r in planner_runs(config)
    ]
    saved = {"demo": config.to_dict(), "command": command, "planners": rows, "train": asdict(train_args(paths, config))}
    paths.config.write_text(json.dumps(saved, indent=2) + "\n")
    runner = StageRunner(paths.out, config.force, console)
    planned = runner.plan(build_stages(config, paths))
    table = Table(title=f"gendrive demo: {len(planned) + 1} stages into {paths.out}")
    for column in ("#", "stage", "what", "now"):
        table.add_column(column)
    for i, (stage, reuse) in enumerate(planned, start=1):
        table.add_row(str(i), stage.name, stage.description, "reuse" if reuse else "run")
    table.add_row(str(len(planned) + 1), "report", "write report.html from the saved results", "run")
    console.print(table)
    timings: list[StageTiming] = [runner.run(stage, i, len(planned) + 1) for i, (stage, _) in enumerate(planned, 1)]
    console.print(f"[bold][{len(planned) + 1}/{len(planned) + 1}] report[/bold]: writing {paths.report}")
    wall, load, record = time.perf_counter(), os.getloadavg()[0], {"command": command, "machine_start": machine}

    def save_timings(extra: list[StageTiming]) -> dict[str, Any]:
        stages = [asdict(t) for t in [*timings, *extra]]
        record.update(
            stages=stages,
            seconds_run_now=sum(t["seconds"] for t in stages if not t["reused"]),
            seconds_wall=time.perf_counter() - started,
            load_average_end=[round(x, 2) for x in os.getloadavg()],
        )
        paths.timings.write_text(json.dumps(record, indent=2) + "\n")
        return record

    save_timings([])  # the report shows the stages before it
    write_demo_report(paths.out)
    report = StageTiming("report", "write report.html from the saved results", time.perf_counter() - wall)
    report.detail, report.load_average = str(paths.report), (round(load, 2), round(os.getloadavg()[0], 2))
    result = save_timings([report])
    console.print(score_console_table(paths, config))
    reused = sum(t["reused"] for t in result["stages"])
    console.print(
        f"report: {paths.report}; {result['seconds_run_now']:.0f} s of stages run now ({reused} reused), "
        f"timings in {paths.timings}"
    )
    return result
