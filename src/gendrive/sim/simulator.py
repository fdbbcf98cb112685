"""Closed-loop simulation: the planner drives the ego through a recorded scene among the other agents, which replay
the log (`agents="log"`, nuPlan's non-reactive challenge), are reactive IDM agents (`agents="idm"`, the reactive
challenge) or are driven by SUMO (`agents="sumo"`, `gendrive data synth` scenarios; `gendrive.sim.agents`).

Steps of the scenario's `dt` (0.1 s) run from its `current_index` to its last step. As in nuplan-devkit
(@e9241677, `nuplan/planning/simulation/simulation.py::Simulation.propagate`, `controller/two_stage_controller.py`),
each step records the ego state, then (on a replanning step) asks the planner for a trajectory, then moves the
ego: the tracker (LQR or iLQR) turns the trajectory into acceleration and steering-rate commands and the kinematic
bicycle model integrates them. Between replanning steps the last trajectory is held; trackers read it at the
current time, so it is re-timed automatically. The ego starts from its logged state, built like nuPlan's
`get_ego_state_for_lidarpc_token_from_db`: logged pose and body-frame velocity and acceleration, zero steering
angle and yaw rate. Reactive agents move after the ego from the same step's states, as the devkit's observation
is updated after the ego controller (SUMO also gets the ego's next pose, where its ego vehicle is placed during the
SUMO step); the planner observes them as simulated, and the history's scenario holds them (the metrics score
against what they did).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from gendrive.control import KinematicBicycleModel, VehicleParameters, get_tracker, pacifica
from gendrive.control.state import EgoState, stack_states
from gendrive.control.trajectory import Trajectory
from gendrive.data.scenario import AgentTracks, Scenario
from gendrive.planning.base import MIN_PLAN_HORIZON_S, Planner, PlannerInput
from gendrive.sim.agents import AGENT_MODELS, SUMO_BACKENDS, SumoAgents, open_agents
from gendrive.sim.history import SimulationHistory

NO_FUTURE = "no future to simulate"  # why a history-only scene (e.g. a test-split file) cannot be simulated


def has_future(scenario: Scenario) -> bool:
    """True when the scenario has at least one step after its current one (test-split files have none)."""
    return scenario.num_steps - 1 - scenario.current_index >= 1


class SimulationError(RuntimeError):
    """The closed loop could not go on (a planner returned an unusable trajectory, the scene is too short, ...)."""


@dataclass(frozen=True)
class SimulationConfig:
    """Closed-loop settings.

    Attributes:
        replan_interval_s: time between planner calls [s]: 1.0 is the paper's 1 Hz, 0.1 replans every step.
        tracker: `lqr` or `ilqr` (the paper's).
        vehicle: the simulated ego's geometry (nuPlan's Pacifica).
        agents: `log` (the other agents replay the recording), `idm` (vehicles are reactive IDM agents) or `sumo`
            (SUMO drives the vehicles and pedestrians of a `gendrive data synth` scenario).
        sumo_roots: folders the SUMO files of synthetic scenarios are found under (`sumo`: their dataset's folder,
            a benchmark's `scenarios/`), absolute.
        sumo_backend: how SUMO is driven (`sumo`): `auto` (libsumo where it can be used, else TraCI), `libsumo` or
            `traci` (`gendrive.sim.agents.sumo_link`): the same SUMO, the same trajectories.
        horizon_s: stop the closed loop this long after the current time [s] (None: at the scenario's last step).
            The scenario is cut there (`cut_after`), so the metrics score the same span of the log: suites whose
            scenarios last 15 s (nuPlan, SUMO) and 8 s (WOMD) can be compared at one horizon.
    """

    replan_interval_s: float = 1.0
    tracker: str = "ilqr"
    vehicle: VehicleParameters = field(default_factory=pacifica)
    agents: str = "log"
    sumo_roots: tuple[str, ...] = ()
    sumo_backend: str = "auto"
    horizon_s: float | None = None

    def __post_init__(self) -> None:
        if self.horizon_s is not None and not self.horizon_s > 0:
            raise ValueError(f"horizon_s must be positive (or None for the whole scenario), got {self.horizon_s}")
        if self.agents not in AGENT_MODELS:
            raise ValueError(f"agents must be one of {', '.join(AGENT_MODELS)}, got {self.agents!r}")
        if self.sumo_backend not in SUMO_BACKENDS:
            raise ValueError(f"sumo_backend must be one of {', '.join(SUMO_BACKENDS)}, got {self.sumo_backend!r}")

    def to_dict(self) -> dict:
        return asdict(self)


def initial_ego_state(scenario: Scenario, vehicle: VehicleParameters) -> EgoState:
    """The logged ego at the scenario's current step as a rear-axle `EgoState`."""
    tracks, row, i = scenario.agents, scenario.ego_index, scenario.current_index
    heading = float(tracks.heading[row, i])
    c, s = np.cos(heading), np.sin(heading)
    vx, vy = float(tracks.vx[row, i]), float(tracks.vy[row, i])
    ax = ay = 0.0
    if i > 0 and tracks.valid[row, i - 1]:
        dvx = (vx - float(tracks.vx[row, i - 1])) / scenario.dt
        dvy = (vy - float(tracks.vy[row, i - 1])) / scenario.dt
        ax, ay = c * dvx + s * dvy, -s * dvx + c * dvy
    return EgoState.from_center(
        tracks.x[row, i],
        tracks.y[row, i],
        heading,
        vx=c * vx + s * vy,
        vy=-s * vx + c * vy,
        ax=ax,
        ay=ay,
        time_s=i * scenario.dt,
        vehicle=vehicle,
    )


def through(scenario: Scenario, last: int) -> Scenario:
    """The scenario's steps up to and including `last` (agents and traffic lights; the current step unchanged)."""
    lights = replace(scenario.traffic_lights, state=scenario.traffic_lights.state[:, : last + 1])
    return replace(scenario, agents=scenario.agents.slice_steps(0, last + 1), traffic_lights=lights)


def cut_after(scenario: Scenario, horizon_s: float) -> Scenario:
    """The scenario without its steps more than `horizon_s` after the current one (unchanged if it is shorter)."""
    last = scenario.current_index + max(1, round(horizon_s / scenario.dt))
    return scenario if last >= scenario.num_steps - 1 else through(scenario, last)


def observe(scenario: Scenario, step: int, history: EgoState) -> Scenario:
    """The scene cut at `step`, with the ego's track from `scenario.current_index` on replaced by `history`."""
    cut = through(scenario, step)
    tracks = cut.agents
    row, start = scenario.ego_index, scenario.current_index
    fields = {name: getattr(tracks, name).copy() for name in ("x", "y", "heading", "vx", "vy", "valid")}
    heading = history.heading
    c, s = np.cos(heading), np.sin(heading)
    fields["x"][row, start:] = history.center_x
    fields["y"][row, start:] = history.center_y
    fields["heading"][row, start:] = heading
    fields["vx"][row, start:] = c * history.vx - s * history.vy
    fields["vy"][row, start:] = s * history.vx + c * history.vy
    fields["valid"][row, start:] = True
    length, width = tracks.length.copy(), tracks.width.copy()
    length[row], width[row] = history.vehicle.length, history.vehicle.width
    agents = AgentTracks(
        **{**{n: getattr(tracks, n) for n in ("ids", "types", "height")}, **fields}, length=length, width=width
    )
    return replace(cut, agents=agents, current_index=step)


class Simulator:
    """Runs planners closed loop (see the module docstring)."""

    def __init__(self, config: SimulationConfig | None = None) -> None:
        self.config = config or SimulationConfig()
        self.bicycle = KinematicBicycleModel()

    def run(self, scenario: Scenario, planner: Planner) -> SimulationHistory:
        """Simulate `scenario` from its current step to its end (or `horizon_s` after it) with `planner`."""
        cfg, dt = self.config, scenario.dt
        if cfg.horizon_s is not None:
            scenario = cut_after(scenario, cfg.horizon_s)
        start, end = scenario.current_index, scenario.num_steps - 1
        if not has_future(scenario):
            raise SimulationError(f"scenario {scenario.scenario_id!r} has {NO_FUTURE}")
        every = max(1, round(cfg.replan_interval_s / dt))
        tracker = get_tracker(cfg.tracker)
        ego = initial_ego_state(scenario, cfg.vehicle)
        planner.initialize(scenario if planner.uses_log_future else observe(scenario, start, stack_states([ego])))
        states, plans, plan_times = [ego], [], []
        trajectory: Trajectory | None = None
        settings = cfg.to_dict()
        with open_agents(cfg.agents, scenario, cfg.vehicle, cfg.sumo_roots, cfg.sumo_backend) as agents:
            if isinstance(agents, SumoAgents):
                settings["sumo_backend"] = agents.backend  # the one that ran, `auto` resolved
            for step in range(start, end + 1):
                if (step - start) % every == 0:
                    past = stack_states(states)
                    scene = scenario if agents is None else replace(scenario, agents=agents.tracks())
                    planner_input = PlannerInput(observe(scene, step, past), ego, past, step, step * dt)
                    t0 = time.perf_counter()
                    trajectory = planner.plan(planner_input)
                    plan_times.append(time.perf_counter() - t0)
                    self._check(trajectory, step * dt, planner, scenario)
                    plans.append((step, trajectory))
                if step == end:
                    break
                accel, steering_rate = tracker.track(ego, trajectory)
                nxt = self.bicycle.propagate(ego, accel, steering_rate, dt)
                nxt = replace(nxt, time_s=(step + 1) * dt)
                if agents is not None:
                    agents.step(step, ego, nxt)
                ego = nxt
                states.append(ego)
            simulated = scenario if agents is None else replace(scenario, agents=agents.tracks())
        return SimulationHistory(
            scenario=simulated,
            steps=np.arange(start, end + 1),
            ego=stack_states(states),
            plans=plans,
            planning_time_s=np.asarray(plan_times),
            planner=planner.name,
            config=settings,
        )

    @staticmethod
    def _check(trajectory: Trajectory, now: float, planner: Planner, scenario: Scenario) -> None:
        if not isinstance(trajectory, Trajectory) or trajectory.batched:
            raise SimulationError(f"planner {planner.name!r} must return one gendrive Trajectory")
        if trajectory.start_time > now + 1e-6:
            raise SimulationError(
                f"planner {planner.name!r} returned a trajectory starting at {trajectory.start_time:.2f} s, after "
                f"the current time {now:.2f} s ({scenario.scenario_id})"
            )
        if trajectory.end_time < now + MIN_PLAN_HORIZON_S - 1e-6:
            raise SimulationError(
                f"planner {planner.name!r} returned a trajectory of {trajectory.end_time - now:.2f} s; at least "
                f"{MIN_PLAN_HORIZON_S} s are required ({scenario.scenario_id})"
            )
