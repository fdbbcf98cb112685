"""Closed-loop evaluation of fine-tuning checkpoints (`gendrive train ddpo --eval-every N --eval-data DIR`).

Paper Table III: the closed-loop score of the fine-tuned policy peaks (at 1000 steps there) and then falls as the
policy exploits the reward. `ClosedLoopValidator` is the `gendrive.train.ddpo.Validator` that tells when: it runs
`gendrive.sim.evaluate.evaluate` with the `gendrive` planner on a checkpoint over a small validation suite and
returns the Table I columns; the loop keeps the best checkpoint. The suite should be disjoint from both the
fine-tuning contexts (`check_disjoint`) and the benchmark the final model is reported on.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

from gendrive.features.dataset import CachedSamples
from gendrive.sim.evaluate import EvalConfig, eval_scenarios, evaluate


@dataclass(frozen=True)
class ClosedLoopValidator:
    """Evaluates a generator checkpoint closed loop (nuPlan CLS-NR scores), as `gendrive eval` would.

    Attributes:
        data: the validation suite (a converted dataset or raw files).
        samples: scenes generated per plan (1: the paper's "single").
        select: the plan selection rule with samples > 1 (`pdm` or `medoid`).
        workers: evaluation processes (1: in this process; more run the planner on CPU, as forked workers cannot
            use the parent's CUDA context).
        limit: evaluate only the first `limit` scenarios.
        seed: the planner's noise seed.
    """

    data: str
    samples: int = 1
    select: str = "pdm"
    workers: int = 1
    limit: int | None = None
    seed: int = 0

    def config(self, checkpoint: str | Path) -> EvalConfig:
        """The evaluation settings for `checkpoint`."""
        options = (f"select={self.select}", f"seed={self.seed}") + (("device=cpu",) if self.workers > 1 else ())
        return EvalConfig(
            data=self.data,
            planner="gendrive",
            checkpoint=str(checkpoint),
            samples=self.samples,
            options=options,
            workers=self.workers,
            limit=self.limit,
        )

    def scenario_ids(self) -> set[str]:
        """The ids of the suite's evaluated scenarios."""
        scenarios = eval_scenarios(self.config(""), on_error=lambda _: None)
        return {s.scenario_id for s in itertools.islice(scenarios, self.limit)}

    def __call__(self, checkpoint: Path, out: Path) -> dict[str, float | None]:
        """Evaluate `checkpoint`, writing `gendrive eval`'s files into `out`; returns score, collision, progress
        and the number of scored scenarios."""
        summary = evaluate(self.config(checkpoint), out)
        return {key: summary[key] for key in ("score", "collision", "progress", "scenarios_scored")}


def check_disjoint(samples: CachedSamples, validator: ClosedLoopValidator) -> None:
    """Raise `ValueError` when fine-tuning contexts come from scenarios of the validation suite."""
    shared = set(samples.manifest["samples"][samples.split]["scenario_id"]) & validator.scenario_ids()
    if shared:
        shown = ", ".join(sorted(shared)[:5]) + (f" and {len(shared) - 5} more" if len(shared) > 5 else "")
        raise ValueError(
            f"{len(shared)} scenario(s) of the validation suite {validator.data} are also fine-tuning contexts "
            f"({shown}): use a suite disjoint from the cache's {samples.split} split"
        )
