"""Good and bad cases of a generative planner for the report: pick scenarios by score, replay them, record one step.

The closed loop is deterministic (the planner's noise is seeded by scenario and step), so re-simulating a scenario
reproduces the evaluated run exactly; this time every planning step's generation is kept (`RecordingPlanner`).
The pictured step is the last replanning step at least `LEAD_S` before the first at-fault collision, else before
the ego first leaves the drivable area, else the middle replanning step.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gendrive.control.trajectory import Trajectory
from gendrive.data.scenario import Scenario
from gendrive.planning import Planner, PlannerInput
from gendrive.planning.gendrive_planner import GenDrivePlan, GenDrivePlanner
from gendrive.report.cases import CaseRecord
from gendrive.sim.history import SimulationHistory
from gendrive.sim.metrics import MetricContext
from gendrive.sim.metrics.collision import scenario_collisions
from gendrive.sim.metrics.drivable_area import MAX_VIOLATION_DISTANCE, corner_distance_off_road
from gendrive.sim.simulator import SimulationConfig, Simulator

#: how long before an infraction the pictured plan was made [s]
LEAD_S = 1.0


class RecordingPlanner(Planner):
    """A Gen-Drive planner that keeps every planning step's `GenDrivePlan`.

    Args:
        inner: the planner to run.
    """

    def __init__(self, inner: GenDrivePlanner) -> None:
        self.inner = inner
        self.name = inner.name
        self.plans: list[GenDrivePlan] = []

    def initialize(self, scenario: Scenario) -> None:
        self.inner.initialize(scenario)
        self.plans = []

    def plan(self, planner_input: PlannerInput) -> Trajectory:
        trajectory = self.inner.plan(planner_input)
        self.plans.append(self.inner.last_plan)
        return trajectory


def pick_cases(rows: list[dict[str, Any]], count: int) -> list[tuple[str, dict[str, Any]]]:
    """The `count` best and `count` worst scored rows of a `scenarios.csv` (fewer when there are fewer rows;
    a scenario is picked once), as (kind, row), best first then worst first."""
    scored = sorted((r for r in rows if not r.get("error")), key=lambda r: (-float(r["score"]), r["scenario_id"]))
    good = scored[: min(count, (len(scored) + 1) // 2)]
    bad = [r for r in scored[::-1] if r not in good][:count]
    return [("good", r) for r in good] + [("bad", r) for r in bad]


def key_moment(history: SimulationHistory, plan_steps: np.ndarray) -> tuple[int, str]:
    """The pictured replanning step and why it was chosen (see the module docstring).

    Args:
        history: the simulation.
        plan_steps: (K,) scenario steps of the planning calls, increasing.
    """
    context = MetricContext(history)
    found = scenario_collisions(context)
    first = found.step[0][found.at_fault[0]]
    off = (corner_distance_off_road(context.map_index, context.ego_corners) >= MAX_VIOLATION_DISTANCE).any(axis=-1)
    lead = round(LEAD_S / history.scenario.dt)
    for what, sample in (
        ("the first at-fault collision", int(first.min()) if len(first) else None),
        ("the ego first leaves the drivable area", int(np.argmax(off)) if off.any() else None),
    ):
        if sample is not None:
            event = int(history.steps[sample])
            before = plan_steps[plan_steps <= event - lead]
            step = int(before[-1]) if len(before) else int(plan_steps[0])
            return step, f"planned {(event - step) * history.scenario.dt:.1f} s before {what}"
    step = int(plan_steps[len(plan_steps) // 2])
    return step, "the middle planning step (no collision, always on the drivable area)"


def record_case(
    scenario: Scenario,
    planner: GenDrivePlanner,
    simulation: SimulationConfig,
    kind: str,
    label: str,
    row: dict[str, Any],
    metric_names: tuple[str, ...],
) -> CaseRecord:
    """Re-simulate one evaluated scenario with `planner` and record its key moment.

    Args:
        scenario: the scenario (as evaluated).
        planner: the evaluated planner (same options: same plans).
        simulation: the evaluation's simulation settings.
        kind: `good` or `bad`.
        label: the planner's row label.
        row: its `scenarios.csv` row.
        metric_names: the metric columns of the row.
    """
    recorder = RecordingPlanner(planner)
    history = Simulator(simulation).run(scenario, recorder)
    steps = np.array([p.step for p in recorder.plans])
    step, moment = key_moment(history, steps)
    plan = recorder.plans[int(np.flatnonzero(steps == step)[0])]
    plans = plan.plans
    return CaseRecord(
        kind=kind,
        planner=label,
        scenario_id=scenario.scenario_id,
        score=float(row["score"]),
        metrics={name: float(row[name]) for name in metric_names},
        step=step,
        moment=moment,
        selected=plan.selection.index,
        ego_states=history.ego_poses(),
        plans_xy=np.stack([plans.x, plans.y], axis=-1),
        plan_scores=np.asarray(plan.selection.scores, dtype=np.float64),
        scenes_xy=plan.scenes_xy,
        scenes_heading=plan.scenes_heading,
        agent_index=plan.agent_index,
    )
