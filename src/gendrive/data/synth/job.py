"""`synthesize`: the whole `gendrive data synth` job, from a seed to a directory of scenario shards.

The job is a sequence of independent SUMO runs. Run k draws its own town and demand from
`SeedSequence([seed, k])`, simulates `warmup` seconds plus as many windows as its share of the scenarios needs,
cuts the recording into `scenarios_per_run` scenarios and writes them to `shard-<k>.arrow`. Its SUMO files stay in
`networks/run-<k>/` (plain XML, `town.net.xml`, `town.rou.xml`, `town.add.xml`, `town.sumocfg`), referenced from
every scenario's `metadata["sumo"]` with the window's begin time, its current time and the ego's vehicle id, so
that a closed-loop simulation can reload the same traffic (`sumo -c town.sumocfg`, run to `current_time`, then take
over the ego: `gendrive eval --agents sumo`). SUMO's state at each scenario's current time is saved too
(`networks/run-<k>/states/t<time>.xml.gz`, `metadata["sumo"]["state"]`), so that the closed loop loads the town
there instead of simulating the minutes before it again.

Runs are spread over `workers` processes. The job is resumable: a run whose shard and `run.json` exist is not
redone, and asking for more scenarios later adds runs. The same seed and configuration give byte-identical files.
A run that fails is reported (in the returned report, `failures.jsonl` and `manifest.json`) and the others go on:
scenarios requested = written + failed + short (runs that found fewer egos than asked for).
"""

from __future__ import annotations

import json
import shutil
import traceback
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from gendrive import __version__
from gendrive.data.errors import ReadError, ScenarioError
from gendrive.data.outdir import claim_output_dir
from gendrive.data.serialize import FORMAT_VERSION
from gendrive.data.shards import MANIFEST, SCHEMA, write_shard
from gendrive.data.synth.demand import DemandConfig, write_demand
from gendrive.data.synth.netfile import read_net
from gendrive.data.synth.scenes import SceneConfig, SceneCutter, window_starts, window_times
from gendrive.data.synth.simulate import STEP_LENGTH, SimConfig, run_simulation, write_sumocfg
from gendrive.data.synth.sumo import SumoError, sumo_version
from gendrive.data.synth.tags import SCENARIO_TYPES
from gendrive.data.synth.town import TownConfig, build_network, plan_town
from gendrive.data.synth.townmap import town_map
from gendrive.data.synth.tracks import VehicleTypes

CONFIG_FILE = "synth_config.json"
KIND = "gendrive synthetic dataset (Eclipse SUMO)"
FAILURES = "failures.jsonl"
RUN_SUMMARY = "run.json"
NETWORKS = "networks"
STATES = "states"


@dataclass(frozen=True)
class SynthConfig:
    """Everything that shapes a synthetic dataset (saved as `synth_config.json` next to the shards).

    Attributes:
        town, demand, sim, scenes: the stages' settings.
        scenarios_per_run: scenarios cut from one SUMO run (one town).
        warmup: simulated time before the first window, for the town to fill with traffic [s].
        window_slack: windows simulated per window needed at `egos_per_window` (some windows yield fewer egos).
    """

    town: TownConfig = field(default_factory=TownConfig)
    demand: DemandConfig = field(default_factory=DemandConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    scenes: SceneConfig = field(default_factory=SceneConfig)
    scenarios_per_run: int = 50
    warmup: float = 60.0
    window_slack: float = 1.5

    def to_json(self) -> dict:
        return asdict(self)

    def run_end(self, count: int) -> float:
        """Simulated end time [s] of a run that must yield `count` scenarios."""
        sc = self.scenes
        windows = int(np.ceil(count / sc.egos_per_window * self.window_slack)) + 1
        return self.warmup + (windows - 1) * sc.window_stride + sc.num_steps * 0.1 + 1.0


@dataclass
class RunResult:
    """What one run produced: its index, scenario count, tag counts, and the error if it failed."""

    run: int
    requested: int
    written: int = 0
    tags: dict[str, int] = field(default_factory=dict)
    error: str = ""


@dataclass
class SynthReport:
    """The outcome of a `synthesize` call.

    Attributes:
        out: the dataset directory.
        requested, written: scenario counts (written includes runs resumed from disk).
        resumed: runs found complete on disk and not redone.
        failures: (run, error) of the runs that failed.
        shortfall: scenarios missing from runs that succeeded but found too few egos.
        tags: scenario-type counts over the dataset.
    """

    out: Path
    requested: int
    written: int = 0
    resumed: int = 0
    failures: list[tuple[int, str]] = field(default_factory=list)
    shortfall: int = 0
    tags: dict[str, int] = field(default_factory=dict)


def run_seeds(seed: int, run: int) -> tuple[np.random.Generator, int]:
    """The generator that draws run `run`'s town and demand, and SUMO's `--seed` for it."""
    ss = np.random.SeedSequence([seed, run])
    return np.random.default_rng(ss), int(ss.generate_state(1)[0] % (2**31 - 1))


def shard_name(run: int) -> str:
    return f"shard-{run:05d}.arrow"


def run_dir(out: Path, run: int) -> Path:
    return out / NETWORKS / f"run-{run:05d}"


def state_files(folder: Path, config: SynthConfig, end: float) -> dict[float, Path]:
    """Current time [s] of every window a run simulated until `end` can cut -> where SUMO's state then is saved."""
    num_steps = int(np.rint((end - config.warmup) / STEP_LENGTH))
    times = [
        window_times(config.warmup, k, config.scenes, STEP_LENGTH)[1]
        for k in window_starts(num_steps, config.scenes, STEP_LENGTH)
    ]
    return {t: folder / STATES / f"t{t:.1f}.xml.gz" for t in times}


def synthesize_run(out: Path, seed: int, run: int, count: int, config: SynthConfig) -> RunResult:
    """Draw, simulate and cut one run; write its shard and `run.json`. Failures come back in `RunResult.error`."""
    result = RunResult(run=run, requested=count)
    folder = run_dir(out, run)
    try:
        if folder.exists():
            shutil.rmtree(folder)
        rng, sumo_seed = run_seeds(seed, run)
        net_path = build_network(plan_town(rng, config.town), folder)
        net = read_net(net_path)
        town = town_map(net)
        end = config.run_end(count)
        routes, additional = write_demand(net, rng, folder, end, config.demand, seed=sumo_seed)
        cfg = write_sumocfg(folder, net_path, routes, additional, end, sumo_seed, config.sim)
        states = state_files(folder, config, end)
        rec = run_simulation(cfg, config.warmup, end, workdir=folder, states=states)
        rel = folder.relative_to(out).as_posix()
        meta = {
            "town": f"town-s{seed}-r{run:05d}",
            "sumo": {
                "config": f"{rel}/{cfg.name}",
                "network": f"{rel}/{net_path.name}",
                "routes": f"{rel}/{routes.name}",
                "additional": f"{rel}/{additional.name}",
                "seed": sumo_seed,
                "step_length": rec.dt,
                "version": sumo_version(),
            },
            "synth": {"seed": seed, "run": run},
        }
        cutter = SceneCutter(rec, VehicleTypes.read(routes), town, config.scenes, seed=sumo_seed, metadata=meta)
        scenarios = cutter.cut(count, prefix=f"sumo-s{seed}-r{run:05d}")
        used = {s.metadata["sumo"]["current_time"] for s in scenarios}
        for s in scenarios:
            s.metadata["sumo"]["state"] = states[s.metadata["sumo"]["current_time"]].relative_to(out).as_posix()
        for t, path in states.items():
            if t not in used:
                path.unlink()
        result.written = write_shard(out / shard_name(run), scenarios)
        result.tags = {t: sum(t in s.tags for s in scenarios) for t in sorted({t for s in scenarios for t in s.tags})}
        (folder / RUN_SUMMARY).write_text(json.dumps(asdict(result), indent=1, sort_keys=True) + "\n")
    except (SumoError, ReadError, ScenarioError, OSError, ValueError) as exc:
        result.error = f"{type(exc).__name__}: {exc}"
    except Exception as exc:  # a bug in one run must not stop the others; the report carries the traceback
        result.error = f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=3)}"
    return result


def _completed(out: Path, run: int, count: int) -> RunResult | None:
    summary = run_dir(out, run) / RUN_SUMMARY
    if not (summary.exists() and (out / shard_name(run)).exists()):
        return None
    result = RunResult(**json.loads(summary.read_text()))
    return result if result.requested == count and not result.error else None


def _check_config(out: Path, seed: int, config: SynthConfig) -> None:
    claim_output_dir(out, KIND, markers=(CONFIG_FILE,))
    path = out / CONFIG_FILE
    wanted = json.loads(json.dumps({"seed": seed, "config": config.to_json()}))  # tuples as JSON lists
    if path.exists():
        stored = json.loads(path.read_text())
        if stored != wanted:
            raise ReadError(
                path, "the directory holds a synthetic dataset made with another seed or configuration; "
                "use a new --out directory (or the same --seed) to resume"
            )  # fmt: skip
    else:
        out.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(wanted, indent=1, sort_keys=True) + "\n")


def synthesize(
    out: str | Path,
    num_scenarios: int,
    seed: int = 0,
    workers: int = 1,
    config: SynthConfig = SynthConfig(),
    on_run: Callable[[RunResult], None] | None = None,
) -> SynthReport:
    """Generate `num_scenarios` SUMO scenarios into `out` (see the module docstring).

    Args:
        out: dataset directory (created; resumed when it holds a dataset of the same seed and configuration).
        num_scenarios: scenarios to produce.
        seed: master seed.
        workers: parallel SUMO runs.
        config: generation settings.
        on_run: called in the main process after each run (done or resumed), e.g. to advance a progress bar.

    Returns:
        The report; `manifest.json` in `out` holds the same counts.
    """
    out = Path(out)
    if num_scenarios < 1:
        raise ValueError(f"num_scenarios must be positive, got {num_scenarios}")
    _check_config(out, seed, config)
    per = config.scenarios_per_run
    counts = [min(per, num_scenarios - k * per) for k in range(int(np.ceil(num_scenarios / per)))]
    report = SynthReport(out=out, requested=num_scenarios)
    results: dict[int, RunResult] = {}
    todo = []
    for run, count in enumerate(counts):
        done = _completed(out, run, count)
        if done is None:
            todo.append((run, count))
        else:
            results[run] = done
            report.resumed += 1
            if on_run:
                on_run(done)
    if workers > 1 and len(todo) > 1:
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            futures = [pool.submit(synthesize_run, out, seed, run, count, config) for run, count in todo]
            for fut in as_completed(futures):
                res = fut.result()
                results[res.run] = res
                if on_run:
                    on_run(res)
    else:
        for run, count in todo:
            res = synthesize_run(out, seed, run, count, config)
            results[run] = res
            if on_run:
                on_run(res)
    for run in sorted(results):
        res = results[run]
        if res.error:
            report.failures.append((run, res.error))
        else:
            report.written += res.written
            report.shortfall += res.requested - res.written
            for t, n in res.tags.items():
                report.tags[t] = report.tags.get(t, 0) + n
    _write_manifest(out, seed, config, counts, results, report)
    return report


def _write_manifest(
    out: Path, seed: int, config: SynthConfig, counts: list[int], results: dict[int, RunResult], report: SynthReport
) -> None:
    """`manifest.json` and `failures.jsonl`, in the layout of `gendrive.data.convert`'s (no timestamp and no worker
    count, so that a dataset's files do not depend on when or how parallel it was made)."""
    failures = [
        {"path": run_dir(Path("."), r).as_posix(), "format": "sumo", "reason": e, "records": results[r].requested}
        for r, e in report.failures
    ]
    (out / FAILURES).write_text("".join(json.dumps(f) + "\n" for f in failures))
    failed = sum(f["records"] for f in failures)
    summary = (
        f"requested {report.requested} scenarios = written {report.written} + failed {failed} "
        f"({len(failures)} runs) + short {report.shortfall}; {len(counts)} SUMO runs of up to "
        f"{config.scenarios_per_run} scenarios, seed {seed}"
    )
    manifest = {
        "kind": KIND,
        "source": "sumo",
        "gendrive_version": __version__,
        "format_versions": {"scenario_payload": FORMAT_VERSION, "shard_columns": SCHEMA.names},
        "options": {"seed": seed, "scenarios": report.requested, "scenarios_per_run": config.scenarios_per_run},
        "counts": {
            "requested": report.requested,
            "written": report.written,
            "failed": failed,
            "failed_runs": len(failures),
            "short": report.shortfall,
        },
        "summary": summary,
        "shards": [shard_name(r) for r in range(len(counts)) if r in results and not results[r].error],
        "networks": [
            run_dir(Path("."), r).as_posix() for r in range(len(counts)) if r in results and not results[r].error
        ],
        "files": {"failures": FAILURES, "config": CONFIG_FILE},
        "scenario_types": {t: report.tags.get(t, 0) for t in SCENARIO_TYPES},
        "tags": dict(sorted(report.tags.items())),
        "sumo_version": sumo_version(),
    }
    tmp = out / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps(manifest, indent=1) + "\n")
    tmp.replace(out / MANIFEST)
