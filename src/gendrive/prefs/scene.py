"""`GeneratedScene`: one stored scene (S generated joint futures of one context) with its source scenario, and
its views in the simulator's terms: agent boxes, the global frame, the ego's plans, and each sample as a
`SimulationHistory` that the closed-loop metrics score.

A generated scene covers the N_a agents the generator predicts, from the sample time t for T_f x 0.5 s. As a
simulation of the recording (`history`): the logged ego stays in the scenario (the metrics compare the ego with the
expert), the simulated ego is sample j's ego, integrated every 0.1 s by the dynamics model (the generator's own
dense rollout), and the other agents are the sample's generated agents, rolled out from the stored actions at
the same 0.1 s steps; agents the generator does not predict are not part of the scene. The simulated ego has the
closed loop's vehicle (nuPlan's Pacifica), as when a planner drives.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
import torch

from gendrive.control.state import EgoState, stack_states
from gendrive.control.trajectory import Trajectory
from gendrive.control.vehicle import VehicleParameters, pacifica
from gendrive.data.roadmap import TrafficLights
from gendrive.data.scenario import AgentTracks, Scenario
from gendrive.features.frames import heading_to_global, to_global
from gendrive.features.sample import SampleBuilder
from gendrive.features.spec import AgentFeature, FeatureConfig, FutureFeature
from gendrive.geometry.angles import unwrap_angle
from gendrive.geometry.boxes import box_corners
from gendrive.models.dynamics import Unicycle, state_from_history
from gendrive.models.generator import Generation
from gendrive.planning.base import PlannerInput
from gendrive.planning.ego_plans import ego_plans_to_trajectories
from gendrive.sim.history import SimulationHistory
from gendrive.sim.simulator import initial_ego_state, observe
from gendrive.train.preference_store import CONTEXT, scene_arrays


@dataclass(frozen=True, eq=False)
class GeneratedScene:
    """A stored scene and its source recording.

    Attributes:
        scene_id: its id in the preference store.
        key: `<scenario id>@<step>`.
        step: the scenario step of the sample time t.
        scenario: the full source recording.
        arrays: the scene file's arrays (`gendrive.train.preference_store.SCENE_ARRAYS` and the context sample).
        config: the feature config of the context sample.
    """

    scene_id: int
    key: str
    step: int
    scenario: Scenario
    arrays: dict[str, np.ndarray]
    config: FeatureConfig

    @classmethod
    def from_actions(
        cls, scenario: Scenario, step: int, actions: np.ndarray, config: FeatureConfig, dt: float = 0.1
    ) -> GeneratedScene:
        """A scene made from given joint actions instead of a generator (tests, examples, benchmarks of judges).

        Args:
            scenario: the recording; the context is its sample at `step` (`gendrive.features.SampleBuilder`).
            step: the scenario step of the sample time t.
            actions: (S, N_a, T_f, 2) joint actions [m/s^2, rad/s], the ego first, rolled out by the dynamics
                model f (`gendrive.models.dynamics.Unicycle`) at `dt` as a generator's are.
            config: the sample sizes.
            dt: f's integration step [s].
        """
        sample = SampleBuilder(scenario, config).build(step)
        n = config.num_predicted
        current = state_from_history(torch.from_numpy(sample["agents"][None, :n]).double())
        valid = torch.from_numpy(sample["agents_valid"][None, :n, -1].copy())
        acts = torch.from_numpy(np.asarray(actions, np.float64))[None]
        scenes = Generation.from_actions(Unicycle(config.future_interval, dt), current, acts, valid)
        arrays = scene_arrays(sample, scenes, 0)
        arrays["anchors"] = np.zeros((len(actions), 2), np.float32)
        return cls(1, f"{scenario.scenario_id}@{step}", step, scenario, arrays, config)

    def context(self, key: str) -> np.ndarray:
        """The context sample's array `key` (a `gendrive.features.spec` key, no batch axis)."""
        return self.arrays[CONTEXT + key]

    @property
    def states(self) -> np.ndarray:
        """(S, N_a, T_f, 4) generated states, ego frame."""
        return self.arrays["states"].astype(np.float64)

    @property
    def num_samples(self) -> int:
        return len(self.arrays["states"])

    @property
    def agent_valid(self) -> np.ndarray:
        """(N_a,) bool, real generated agents (the ego is agent 0)."""
        return self.arrays["agent_valid"].astype(bool)

    @property
    def frame(self) -> np.ndarray:
        """(3,) global x, y [m] and heading [rad] of the ego frame."""
        return self.context("frame").astype(np.float64)

    @cached_property
    def current(self) -> np.ndarray:
        """(N_a, 4) the generated agents' states at t (x, y, heading, speed), ego frame."""
        agents = torch.from_numpy(self.context("agents")[: self.config.num_predicted].astype(np.float32))
        return state_from_history(agents).numpy().astype(np.float64)

    @property
    def sizes(self) -> np.ndarray:
        """(N_a, 2) the generated agents' box length and width [m] at t."""
        last = self.context("agents")[: self.config.num_predicted, -1]
        return last[:, [AgentFeature.LENGTH, AgentFeature.WIDTH]].astype(np.float64)

    def boxes(self) -> np.ndarray:
        """(S, N_a, T_f, 4, 2) every generated agent's box corners at every future step, ego frame [m]."""
        s, size = self.states, self.sizes[None, :, None]
        return box_corners(s[..., 0], s[..., 1], s[..., FutureFeature.HEADING], size[..., 0], size[..., 1])

    @property
    def dense_dt(self) -> float:
        """The integration step of the ego's dense plans [s] (0.1 s)."""
        return self.config.future_interval * self.config.future_steps / self.arrays["ego_dense"].shape[1]

    @cached_property
    def dense(self) -> np.ndarray:
        """(S, N_a, T_f x 5, 4) every generated agent at every integration step: f of the stored actions from
        the states at t (the ego's equals `ego_dense`), ego frame."""
        f = Unicycle(self.config.future_interval, self.dense_dt)
        current = torch.from_numpy(self.current[None])
        return f.rollout(current, torch.from_numpy(self.arrays["actions"].astype(np.float64)), dense=True).numpy()

    # -- the simulator's terms -----------------------------------------------------------------------------

    def start_state(self, vehicle: VehicleParameters | None = None) -> EgoState:
        """The logged ego at t as the simulator starts it (rear axle, `vehicle`: Pacifica by default)."""
        return initial_ego_state(replace(self.scenario, current_index=self.step), vehicle or pacifica())

    def planner_input(self, vehicle: VehicleParameters | None = None) -> PlannerInput:
        """What a planner observes at t (the recording cut at the step, the logged ego as the simulated one)."""
        ego = self.start_state(vehicle)
        past = stack_states([ego])
        now = replace(self.scenario, current_index=self.step)
        return PlannerInput(observe(now, self.step, past), ego, past, self.step, self.step * self.scenario.dt)

    def plans(self, vehicle: VehicleParameters | None = None) -> Trajectory:
        """The S ego plans as rear-axle trajectories (arrays (S, T_f x 5 + 1)), global frame, from t on."""
        ego = self.start_state(vehicle)
        speed = float(self.current[0, FutureFeature.SPEED])
        now = self.step * self.scenario.dt
        return ego_plans_to_trajectories(self.arrays["ego_dense"], speed, self.frame, now, self.dense_dt, ego)

    def history(self, sample: int, vehicle: VehicleParameters | None = None) -> SimulationHistory:
        """Sample `sample` as a simulation of the recording (see the module docstring).

        Raises:
            ValueError: the recording's step is not the dynamics model's integration step.
        """
        s = self.scenario
        if abs(s.dt - self.dense_dt) > 1e-6:
            raise ValueError(
                f"scenario {s.scenario_id!r} steps {s.dt} s; generated scenes are integrated at {self.dense_dt} s"
            )
        vehicle = vehicle or pacifica()
        horizon = self.arrays["ego_dense"].shape[1]
        end = self.step + horizon + 1  # steps t ... t + T_f x 5
        steps = np.arange(self.step, end)
        path = np.concatenate([self.current[:, None], self.dense[sample]], axis=1)  # (N_a, H + 1, 4)
        xy = to_global(path[..., [FutureFeature.X, FutureFeature.Y]], self.frame)  # (N_a, H + 1, 2)
        heading = heading_to_global(path[..., FutureFeature.HEADING], self.frame)
        speed = np.maximum(path[..., FutureFeature.SPEED], 0.0)
        ego = EgoState.from_center(
            xy[0, :, 0],
            xy[0, :, 1],
            unwrap_angle(heading[0]),
            vx=speed[0],
            ax=np.gradient(speed[0], s.dt),
            yaw_rate=np.gradient(unwrap_angle(heading[0]), s.dt),
            time_s=self.step * s.dt,
            vehicle=vehicle,
        )
        agents, lights = self._tracks(xy, heading, speed, end), _lights_until(s, end)
        scenario = replace(s, agents=agents, traffic_lights=lights, ego_index=0, current_index=self.step)
        return SimulationHistory(scenario=scenario, steps=steps, ego=ego, planner=f"generated sample {sample}")

    def _tracks(self, xy: np.ndarray, heading: np.ndarray, speed: np.ndarray, end: int) -> AgentTracks:
        """The logged ego (row 0) and the real generated agents over steps [0, end), valid from t on."""
        logged = self.scenario.agents
        row = self.scenario.ego_index
        others = np.flatnonzero(self.agent_valid[1:]) + 1
        num, shape = 1 + len(others), (1 + len(others), end)
        fields = {n: np.zeros(shape) for n in ("x", "y", "heading", "vx", "vy")}
        valid = np.zeros(shape, bool)
        keep = min(end, logged.num_steps)
        for name in fields:
            fields[name][0, :keep] = getattr(logged, name)[row, :keep]
        valid[0, :keep] = logged.valid[row, :keep]
        window = slice(self.step, end)
        fields["x"][1:, window], fields["y"][1:, window] = xy[others, :, 0], xy[others, :, 1]
        fields["heading"][1:, window] = heading[others]
        fields["vx"][1:, window] = speed[others] * np.cos(heading[others])
        fields["vy"][1:, window] = speed[others] * np.sin(heading[others])
        valid[1:, window] = True
        sizes = self.sizes
        types = self.context("agents_type")[: self.config.num_predicted]
        return AgentTracks(
            ids=[str(logged.ids[row])] + [f"generated-{i}" for i in others],
            types=np.concatenate([logged.types[row : row + 1], types[others]]),
            length=np.concatenate([logged.length[row : row + 1], sizes[others, 0]]),
            width=np.concatenate([logged.width[row : row + 1], sizes[others, 1]]),
            height=np.zeros(num),
            valid=valid,
            **fields,
        )


def _lights_until(scenario: Scenario, end: int) -> TrafficLights:
    """The recording's signal states over steps [0, end), the last state held past the recording's end."""
    lights = scenario.traffic_lights
    if len(lights) == 0:
        return TrafficLights.empty(end)
    state = lights.state[:, :end]
    if state.shape[1] < end:
        state = np.pad(state, ((0, 0), (0, end - state.shape[1])), mode="edge")
    return replace(lights, state=state)
