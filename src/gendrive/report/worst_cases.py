"""The lowest-scoring scenarios of an evaluation, re-simulated and written as BEV GIFs (`gendrive eval
--render-worst K`).

The simulation is deterministic, so the K worst rows of `scenarios.csv` are simulated again with the same planner
and settings and drawn with the simulated ego in place of the logged one.
"""

from __future__ import annotations

import csv
from pathlib import Path

from gendrive.report.animate import render_gif
from gendrive.sim.evaluate import EvalConfig, cached_planner, eval_scenarios
from gendrive.sim.simulator import Simulator


def worst_scenario_ids(scenarios_csv: str | Path, count: int) -> list[str]:
    """Ids of the `count` lowest-scoring scored scenarios of an evaluation's `scenarios.csv` (ties by id)."""
    with Path(scenarios_csv).open(newline="") as f:
        scored = [row for row in csv.DictReader(f) if not row["error"]]
    scored.sort(key=lambda row: (float(row["score"]), row["scenario_id"]))
    return [row["scenario_id"] for row in scored[:count]]


def render_worst(config: EvalConfig, out: str | Path, count: int) -> list[Path]:
    """Write `out/worst/<scenario_id>.gif` for the `count` lowest-scoring scenarios of the evaluation in `out`.

    Args:
        config: the settings the evaluation ran with.
        out: the evaluation's output folder (holding `scenarios.csv`).
        count: how many scenarios.

    Returns:
        The GIFs written, worst first.
    """
    out = Path(out)
    ids = worst_scenario_ids(out / "scenarios.csv", count)
    folder = out / "worst"
    folder.mkdir(parents=True, exist_ok=True)
    simulator, wanted, written = Simulator(config.simulation()), set(ids), {}
    for scenario in eval_scenarios(config, on_error=lambda error: None):
        if scenario.scenario_id not in wanted:
            continue
        history = simulator.run(scenario, cached_planner(config.planner, config.planner_options()))
        path = folder / f"{scenario.scenario_id}.gif"
        render_gif(scenario, path, stride=2, ego_states=history.ego_poses())
        written[scenario.scenario_id] = path
    return [written[i] for i in ids if i in written]
