"""`SimulationHistory`: what a closed-loop run produced, the input of every metric."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gendrive.control.state import EgoState, stack_states
from gendrive.control.trajectory import Trajectory
from gendrive.control.vehicle import VehicleParameters, pacifica
from gendrive.data.scenario import Scenario
from gendrive.geometry.angles import unwrap_angle

__all__ = ["SimulationHistory", "logged_ego_history", "stack_states"]  # stack_states now lives in control.state


@dataclass(frozen=True, eq=False)
class SimulationHistory:
    """One simulated scenario.

    Attributes:
        scenario: the full recording; with reactive agents, their tracks from the first simulated step on are
            the simulated ones (the ego's row stays the logged expert).
        steps: (N,) recording step of each simulated sample (the first is `scenario.current_index`).
        ego: (N,) simulated ego states, one per step.
        plans: (step, trajectory) for every planner call.
        planning_time_s: (K,) wall-clock seconds of each planner call.
        planner: the planner's name.
        config: the simulation settings (JSON-serialisable); with SUMO agents, `sumo_backend` is the backend that
            ran (`libsumo` or `traci`), not the `auto` asked for.
    """

    scenario: Scenario
    steps: np.ndarray
    ego: EgoState
    plans: list[tuple[int, Trajectory]] = field(default_factory=list)
    planning_time_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    planner: str = ""
    config: dict = field(default_factory=dict)

    @property
    def num_samples(self) -> int:
        return len(self.steps)

    @property
    def times(self) -> np.ndarray:
        """(N,) time of each sample [s]."""
        return self.steps * self.scenario.dt

    def ego_poses(self) -> np.ndarray:
        """(T, 3) ego box-centre x, y, heading over the whole recording: the logged past (NaN where invalid),
        then the simulated ego; what a renderer draws in place of the logged ego."""
        tracks, row, start = self.scenario.agents, self.scenario.ego_index, int(self.steps[0])
        past = np.stack([tracks.x[row, :start], tracks.y[row, :start], tracks.heading[row, :start]], axis=-1)
        past[~tracks.valid[row, :start]] = np.nan
        simulated = np.stack([self.ego.center_x, self.ego.center_y, self.ego.heading], axis=-1)
        return np.concatenate([past, simulated])


def logged_ego_history(scenario: Scenario, vehicle: VehicleParameters | None = None) -> SimulationHistory:
    """The history a perfect tracker of the log would produce: the logged ego from the current step on, as
    rear-axle states of `vehicle` (Pacifica by default), with accelerations and yaw rates by finite differences.
    Useful to score the expert itself and to test metrics on hand-made motions."""
    vehicle = vehicle or pacifica()
    tracks, row, dt = scenario.agents, scenario.ego_index, scenario.dt
    steps = np.arange(scenario.current_index, scenario.num_steps)
    if not tracks.valid[row, steps].all():
        raise ValueError(f"scenario {scenario.scenario_id!r}: the logged ego has gaps in its future")
    heading = unwrap_angle(tracks.heading[row, steps])
    c, s = np.cos(heading), np.sin(heading)
    vx_g, vy_g = tracks.vx[row, steps].astype(np.float64), tracks.vy[row, steps].astype(np.float64)
    vx, vy = c * vx_g + s * vy_g, -s * vx_g + c * vy_g
    yaw_rate = np.gradient(heading, dt) if len(steps) > 1 else np.zeros(1)
    ego = EgoState.from_center(
        tracks.x[row, steps],
        tracks.y[row, steps],
        heading,
        vx=vx,
        vy=vy,
        ax=np.gradient(vx, dt) if len(steps) > 1 else 0.0,
        yaw_rate=yaw_rate,
        time_s=steps[0] * dt,
        vehicle=vehicle,
    )
    return SimulationHistory(scenario=scenario, steps=steps, ego=ego, planner="perfect_log_tracking")
