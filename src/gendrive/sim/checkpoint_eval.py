"""Closed-loop evaluation of fine-tuning checkpoints (`gendrive train ddpo --eval-every N --eval-data DIR`).

Paper Table III: the closed-loop score of the fine-tuned policy peaks (at 1000 steps there) and then falls as the
policy exploits the reward. `ClosedLoopValidator` is the `gendrive.train.ddpo.Validator` that tells when: it runs
`gendrive.sim.evaluate.evaluate` with the `gendrive` planner on a checkpoint over a small validation suite and
returns the Table I columns; the loop keeps the best checkpoint. The suite should be disjoint from both the
fine-tuning contexts (`check_disjoint`) and the benchmark the final model is reported on.

`sweep_checkpoints` redoes Table III afterwards (`gendrive train ddpo-sweep`): a fine-tuning run's checkpoints at
given steps, each evaluated closed loop on a suite (finished evaluations reused, `gendrive.sim.resume`), score,
collision and progress against the DDPO step in `table3.json`. The paper evaluates them with multiple samples and
the learned evaluator's choice (`samples`, `select=learned`, `evaluator`). Step 0 is the base model when the run
holds no checkpoint of it. The run must keep the swept checkpoints (`gendrive train ddpo --ckpt-every N
--keep-checkpoints 0`).
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from gendrive.data.errors import ReadError
from gendrive.features.dataset import CachedSamples
from gendrive.models.generator import WEIGHTS_FILE
from gendrive.sim.evaluate import EvalConfig, eval_scenarios, evaluate
from gendrive.sim.resume import evaluate_once
from gendrive.train.checkpoint import checkpoint_dir, list_checkpoints

#: the summary figures a closed-loop evaluation of a checkpoint reports (the paper's Table I / III columns)
FIGURES = ("score", "collision", "progress", "scenarios_scored")
SWEEP_FILE = "table3.json"


@dataclass(frozen=True)
class ClosedLoopValidator:
    """Evaluates a generator checkpoint closed loop (nuPlan CLS-NR scores), as `gendrive eval` would.

    Attributes:
        data: the validation suite (a converted dataset or raw files).
        samples: scenes generated per plan (1: the paper's "single").
        select: the plan selection rule with samples > 1 (`pdm`, `medoid` or `learned`).
        workers: evaluation processes (1: in this process; more run the planner on CPU, as forked workers cannot
            use the parent's CUDA context).
        limit: evaluate only the first `limit` scenarios.
        seed: the planner's noise seed.
        evaluator: the scene evaluator of `select=learned` (a `gendrive train reward` run or checkpoint).
        bench: `data` is a built benchmark (`gendrive.sim.bench`, verified before the evaluation).
    """

    data: str
    samples: int = 1
    select: str = "pdm"
    workers: int = 1
    limit: int | None = None
    seed: int = 0
    evaluator: str | None = None
    bench: bool = False

    def config(self, checkpoint: str | Path) -> EvalConfig:
        """The evaluation settings for `checkpoint`."""
        options = (f"select={self.select}", f"seed={self.seed}") + (("device=cpu",) if self.workers > 1 else ())
        if self.evaluator is not None:
            options += (f"evaluator={self.evaluator}",)
        return EvalConfig(
            data=self.data,
            planner="gendrive",
            checkpoint=str(checkpoint),
            samples=self.samples,
            options=options,
            workers=self.workers,
            limit=self.limit,
            bench=self.bench,
        )

    def scenario_ids(self) -> set[str]:
        """The ids of the suite's evaluated scenarios."""
        scenarios = eval_scenarios(self.config(""), on_error=lambda _: None)
        return {s.scenario_id for s in itertools.islice(scenarios, self.limit)}

    def __call__(self, checkpoint: Path, out: Path) -> dict[str, float | None]:
        """Evaluate `checkpoint`, writing `gendrive eval`'s files into `out`; returns score, collision, progress
        and the number of scored scenarios."""
        summary = evaluate(self.config(checkpoint), out)
        return {key: summary[key] for key in FIGURES}


def check_disjoint(samples: CachedSamples, validator: ClosedLoopValidator) -> None:
    """Raise `ValueError` when fine-tuning contexts come from scenarios of the validation suite."""
    shared = set(samples.manifest["samples"][samples.split]["scenario_id"]) & validator.scenario_ids()
    if shared:
        shown = ", ".join(sorted(shared)[:5]) + (f" and {len(shared) - 5} more" if len(shared) > 5 else "")
        raise ValueError(
            f"{len(shared)} scenario(s) of the validation suite {validator.data} are also fine-tuning contexts "
            f"({shown}): use a suite disjoint from the cache's {samples.split} split"
        )


def checkpoint_at(run: str | Path, step: int) -> Path:
    """The checkpoint of fine-tuning run `run` at `step`; step 0 without a checkpoint is the run's base model.

    Raises:
        ReadError: the run holds no complete checkpoint of that step (the message lists those it holds).
    """
    path = checkpoint_dir(run, step)
    if (path / WEIGHTS_FILE).is_file():
        return path
    config = Path(run) / "config.json"
    if step == 0 and config.is_file():
        base = json.loads(config.read_text()).get("ddpo", {}).get("base")
        if base and (Path(base) / WEIGHTS_FILE).is_file():
            return Path(base)
    held = ", ".join(p.name for p in list_checkpoints(run)) or "none"
    raise ReadError(
        path,
        f"no checkpoint of step {step} in this run (it holds: {held}); fine-tune with --ckpt-every dividing the "
        "swept steps and --keep-checkpoints 0 to keep them all",
    )


def sweep_checkpoints(
    run: str | Path,
    steps: Sequence[int],
    validator: ClosedLoopValidator,
    out: str | Path,
    on_step: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Table III: the closed-loop figures of a fine-tuning run's checkpoints against the DDPO step.

    Args:
        run: the `gendrive train ddpo` run folder.
        steps: the DDPO steps to evaluate (every checkpoint is looked up before any evaluation).
        validator: how each checkpoint is evaluated (suite, samples, selection rule, evaluator, workers, limit).
        out: output folder: one `gendrive eval` result folder per step (`step-XXXXXXXX`) and `table3.json`.
        on_step: called with each step's row as it is done.

    Returns:
        The content of `table3.json`: the run, the validator's settings, one row per step (step, checkpoint,
        whether it was reused, score, collision, progress, scenarios scored, bootstrap intervals) and the best step.

    Raises:
        ReadError: a step has no checkpoint (before anything is evaluated); ValueError: no steps.
    """
    if not steps:
        raise ValueError("give at least one DDPO step to evaluate")
    out = Path(out)
    checkpoints = {step: checkpoint_at(run, step) for step in sorted(set(steps))}
    rows = []
    for step, checkpoint in checkpoints.items():
        summary, reused = evaluate_once(validator.config(checkpoint), out / checkpoint_dir(run, step).name)
        row = {"step": step, "checkpoint": str(checkpoint), "reused": reused, **{k: summary[k] for k in FIGURES}}
        row["ci"] = summary.get("ci", {})
        rows.append(row)
        if on_step is not None:
            on_step(row)
    scored = [r for r in rows if r["score"] is not None]
    result = {
        "run": str(run),
        "validator": asdict(validator),
        "rows": rows,
        "best_step": max(scored, key=lambda r: r["score"])["step"] if scored else None,
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / SWEEP_FILE).write_text(json.dumps(result, indent=2) + "\n")
    return result
