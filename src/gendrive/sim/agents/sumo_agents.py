"""SUMO in the loop (`agents="sumo"`): the other vehicles and pedestrians of a `gendrive data synth` scenario are
driven by SUMO itself, stepped in lockstep with the closed loop, with the ego inserted as a vehicle they react to.

A synthetic scenario's `metadata["sumo"]` (`gendrive.data.synth.job`) names the town's `.sumocfg` (network, demand,
seed), the ego's SUMO vehicle, the scenario's current time and, for datasets made since states are saved, SUMO's
state at that time. The town is reloaded from those files, which are found under the folders the scenario was
read from (`SimulationConfig.sumo_roots`: a dataset's folder, a benchmark's `scenarios/`):

* start: the saved state is loaded (`--load-state`, `--begin` at the current time: the vehicles and persons on the
  road with their random number generators, sumo.dlr.de/docs/Simulation/SaveAndLoad.html); without one, the same
  configuration and seed are simulated from their beginning to the current time (the same traffic, SUMO being
  deterministic, but the minutes before the scenario cost seconds of CPU: `benchmarks/sumo_in_loop.py`);
* the ego: the scenario's ego vehicle is taken over; it gets the simulated vehicle's length and width, SUMO's own
  speed and lane-change control are switched off (`setSpeedMode 0`, `setLaneChangeMode 0`), and before every SUMO
  step it is moved to the simulated ego pose of the step reached (`moveToXY`, keepRoute 2: mapped to the nearest
  lane, even off its route, or placed off-road), so SUMO never drives it; its speed is the distance moved over the
  step. During the step, the others plan from the ego's state at its start (SUMO moves a remote-controlled vehicle
  after the others have planned), as reactive IDM agents react to the ego at the step's start
  (`gendrive.sim.agents.idm_agents`): followers keep their car-following gap to it, lane changers look at it;
* every step (0.1 s) the states of the vehicles and persons near the ego (a context subscription on it) become the
  scenario's tracks: front bumper and compass angle to box centre and ENU heading as `gendrive data synth` converts
  them (`gendrive.data.synth.tracks`), sizes from the vehicle types; an agent is valid where its box centre is within
  `radius` of the ego's (the synthetic scenarios' sensor range, `SceneConfig.agent_radius`); agents of the log keep
  their rows and their logged history, agents SUMO brings near later (new departures, or met because the ego went
  elsewhere) get new rows as they appear;
* collisions do not remove vehicles (`--collision.action warn`; the recording removed them): the metrics score what
  the agents did, and the ego stays in the simulation;
* traffic lights: SUMO's programs are fixed-time (`netconvert` static programs), so the scenario's recorded signal
  states are those SUMO shows; the scenario keeps them.

Loading a saved state continues SUMO's traffic close to, not exactly as, the recording (vehicles' sublane and
driver-imperfection state are not all saved): `benchmarks/sumo_in_loop.py` measures how far the first simulated step
is from the log. Anything SUMO cannot load (no `metadata["sumo"]`, missing files, a SUMO error, the ego absent at
the current time) raises `SumoError` with the reason; the evaluation turns it into the scenario's failed row.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import traci.constants as tc

from gendrive.control.state import EgoState
from gendrive.control.vehicle import VehicleParameters
from gendrive.data.scenario import AgentTracks, Scenario
from gendrive.data.synth.scenes import SceneConfig
from gendrive.data.synth.sumo import SumoError
from gendrive.data.synth.tracks import VehicleTypes, box_centre, enu_heading
from gendrive.sim.agents.sumo_link import SumoLink

#: what is read of every agent each step (libsumo uses TraCI's ids)
_VARIABLES = (tc.VAR_POSITION, tc.VAR_ANGLE, tc.VAR_SPEED, tc.VAR_TYPE)
_STATE_FIELDS = ("x", "y", "heading", "vx", "vy")
_TIME_TOLERANCE = 1e-6


@dataclass(frozen=True)
class SumoAgentsConfig:
    """SUMO-in-the-loop settings.

    Attributes:
        radius: agents whose box centre is farther than this from the ego's are not observed [m] (the synthetic
            scenarios' sensor range).
        context_margin: the subscription reaches this much farther (SUMO measures between front bumpers) [m].
        keep_route: `moveToXY`'s keepRoute (2: nearest lane anywhere, or off-road).
        collision_action: SUMO's `--collision.action` (warn: nobody is removed).
        backend: how SUMO is driven, one of `SUMO_BACKENDS` (`auto`: libsumo where it can be used, else TraCI).
    """

    radius: float = field(default_factory=lambda: SceneConfig().agent_radius)
    context_margin: float = 30.0
    keep_route: int = 2
    collision_action: str = "warn"
    backend: str = "auto"


@dataclass(frozen=True)
class SumoFiles:
    """What a synthetic scenario's `metadata["sumo"]` points to, resolved: the `.sumocfg`, the demand (vehicle
    types) and the saved state (None: re-simulate from the configuration's beginning)."""

    config: Path
    routes: Path
    state: Path | None
    ego_vehicle: str
    current_time: float


def sumo_files(scenario: Scenario, roots: tuple[str, ...]) -> SumoFiles:
    """Resolve the SUMO files of `scenario` under the first of `roots` holding its configuration.

    Raises:
        SumoError: the scenario is not from `gendrive data synth`, or its files are under none of `roots`.
    """
    meta = scenario.metadata.get("sumo")
    needed = ("config", "routes", "ego_vehicle", "current_time")
    if not isinstance(meta, dict) or any(k not in meta for k in needed):
        raise SumoError(
            f"scenario {scenario.scenario_id!r} (source {scenario.source!r}) is not from `gendrive data synth`: its "
            f"metadata has no sumo {', '.join(needed)}; only synthetic SUMO scenarios run with SUMO agents"
        )
    for root in map(Path, roots):
        config = root / meta["config"]
        if config.is_file():
            routes = root / meta["routes"]
            if not routes.is_file():
                raise SumoError(f"SUMO route file {routes} of scenario {scenario.scenario_id!r} is missing")
            state = root / meta["state"] if "state" in meta else None
            return SumoFiles(
                config=config.resolve(),
                routes=routes.resolve(),
                state=state.resolve() if state is not None and state.is_file() else None,
                ego_vehicle=str(meta["ego_vehicle"]),
                current_time=float(meta["current_time"]),
            )
    where = ", ".join(roots) if roots else "no folder given (SimulationConfig.sumo_roots)"
    raise SumoError(f"SUMO configuration {meta['config']} of scenario {scenario.scenario_id!r} not found under {where}")


class SumoAgents:
    """The other agents of one closed-loop run, driven by SUMO (module docstring). `step` moves them one
    simulation step on; `close` ends SUMO.

    Args:
        scenario: a `gendrive data synth` scenario; the simulation runs from its `current_index` to its last step.
        roots: folders its `metadata["sumo"]` paths are relative to.
        vehicle: the simulated ego's geometry (SUMO's ego vehicle takes its length and width).
        config: settings.
    """

    def __init__(
        self,
        scenario: Scenario,
        roots: tuple[str, ...],
        vehicle: VehicleParameters,
        config: SumoAgentsConfig | None = None,
    ) -> None:
        self.config = cfg = config or SumoAgentsConfig()
        files = sumo_files(scenario, roots)
        self.files, self.ego_id, self.dt = files, files.ego_vehicle, scenario.dt
        self.start, log = scenario.current_index, scenario.agents
        self.types = VehicleTypes.read(files.routes)
        self._length: dict[str, float] = {}  # vehicle type -> length [m], filled as types are seen
        end = files.current_time + (scenario.num_steps - self.start) * self.dt + 1.0
        args = ["-c", str(files.config), "--end", f"{end:g}", "--collision.action", cfg.collision_action]
        args += ["--no-step-log", "true", "--no-warnings", "true"]
        if files.state is not None:
            args += ["--load-state", str(files.state), "--begin", f"{files.current_time:g}"]
        self.link = SumoLink(args, cfg.backend)
        try:
            self._take_over(files, vehicle)
        except Exception:
            self.close()
            raise
        # tracks: the log's rows (history kept, future filled from SUMO), then the agents SUMO brings near
        self._rows = {str(i): k for k, i in enumerate(log.ids)}
        self._ids, self._types = [str(i) for i in log.ids], list(log.types)
        self._size = np.stack([log.length, log.width, log.height], axis=1).astype(np.float64)
        self._state = np.stack([getattr(log, n).astype(np.float64) for n in _STATE_FIELDS])  # (5, A, T)
        self._valid = log.valid.copy()
        self._state[:, :, self.start + 1 :] = 0.0
        self._valid[:, self.start + 1 :] = False
        self._valid[scenario.ego_index, self.start + 1 :] = log.valid[scenario.ego_index, self.start + 1 :]
        self._state[:, scenario.ego_index] = [getattr(log, n)[scenario.ego_index] for n in _STATE_FIELDS]

    def _take_over(self, files: SumoFiles, vehicle: VehicleParameters) -> None:
        link, ego = self.link, self.ego_id
        if files.state is None:
            link.simulationStep(files.current_time)
        now = float(link.simulation.getTime())
        if abs(now - files.current_time) > _TIME_TOLERANCE:
            raise SumoError(f"SUMO is at {now:g} s, not at the scenario's current time {files.current_time:g} s")
        if ego not in link.vehicle.getIDList():
            raise SumoError(f"the ego vehicle {ego!r} is not in SUMO's simulation at {now:g} s ({files.config})")
        link.vehicle.setSpeedMode(ego, 0)
        link.vehicle.setLaneChangeMode(ego, 0)
        self.destination = link.vehicle.getRoute(ego)[-1]
        link.vehicle.setLength(ego, vehicle.length)
        link.vehicle.setWidth(ego, vehicle.width)
        reach = self.config.radius + self.config.context_margin
        for domain in (tc.CMD_GET_VEHICLE_VARIABLE, tc.CMD_GET_PERSON_VARIABLE):
            link.vehicle.subscribeContext(ego, domain, reach, list(_VARIABLES))
        link.vehicle.subscribe(ego, [tc.VAR_EDGES])  # its route, read after every step without a round trip

    @property
    def backend(self) -> str:
        """The backend that drives this simulation: `libsumo` or `traci` (`auto` resolved)."""
        return self.link.backend

    def close(self) -> None:
        self.link.close()

    def tracks(self) -> AgentTracks:
        """The log's agents and those SUMO brought near, as simulated so far (later steps: not yet valid)."""
        num = len(self._ids)
        fields = {name: self._state[k, :num] for k, name in enumerate(_STATE_FIELDS)}
        return AgentTracks(
            ids=np.asarray(self._ids),
            types=np.asarray(self._types, np.int8),
            length=self._size[:num, 0],
            width=self._size[:num, 1],
            height=self._size[:num, 2],
            valid=self._valid[:num],
            **fields,
        )

    def step(self, step: int, ego: EgoState, next_ego: EgoState) -> None:
        """Move the agents from `step` to `step + 1`: the ego's SUMO vehicle is moved to `next_ego` during the SUMO
        step, the others react to it as it was at `step` (`ego`, where the previous step put it)."""
        link, ego_id, nxt = self.link, self.ego_id, step + 1
        heading = float(next_ego.heading)
        half = next_ego.vehicle.length / 2
        front = (float(next_ego.center_x) + half * np.cos(heading), float(next_ego.center_y) + half * np.sin(heading))
        link.vehicle.moveToXY(ego_id, "", -1, *front, 90.0 - np.degrees(heading), self.config.keep_route)
        link.simulationStep()
        seen = link.vehicle.getContextSubscriptionResults(ego_id) or {}
        # SUMO's context can leave out the ego itself (sumo-s1000000-r00000-002 at 65.6 s: the ego on e13, 8.7 m in)
        if ego_id not in seen and ego_id not in link.vehicle.getIDList():
            now = float(link.simulation.getTime())
            raise SumoError(f"the ego vehicle {ego_id!r} left SUMO's simulation at {now:g} s")
        self._keep_destination()
        others = [i for i in seen if i != ego_id]
        if not others:
            return
        values = [seen[i] for i in others]
        vtypes = [v[tc.VAR_TYPE] for v in values]
        # (A, 4): front bumper x, y [m], compass angle [deg], speed [m/s]
        pose = np.array([(*v[tc.VAR_POSITION], v[tc.VAR_ANGLE], v[tc.VAR_SPEED]) for v in values], dtype=np.float64)
        heading_enu = enu_heading(pose[:, 2])
        cx, cy = box_centre(pose[:, 0], pose[:, 1], heading_enu, self._lengths(vtypes))
        near = np.flatnonzero(np.hypot(cx - next_ego.center_x, cy - next_ego.center_y) <= self.config.radius)
        rows = self._row_indices([others[k] for k in near], [vtypes[k] for k in near])
        speed = pose[:, 3]
        state = np.stack((cx, cy, heading_enu, speed * np.cos(heading_enu), speed * np.sin(heading_enu)))
        self._state[:, rows, nxt] = state[:, near]
        self._valid[rows, nxt] = True

    def _keep_destination(self) -> None:
        """Route the ego on to its logged route's last edge again where `moveToXY` replaced its route.

        With keepRoute 2, `moveToXY` replaces the route by the edges it maps the ego onto whenever it maps the ego
        off its route (in `sumo-s1000000-r00000-002` of sumo-300, onto the internal edge of the junction's other
        turn into e13: route (e12, e13) instead of (-e19, -e7, -e4, -e1, e13, e24)); SUMO would make the ego arrive
        at the end of e13 and remove it.
        """
        link, ego = self.link, self.ego_id
        if link.vehicle.getSubscriptionResults(ego)[tc.VAR_EDGES][-1] == self.destination:
            return
        with contextlib.suppress(link.error):  # no way on from where the planner drove: SUMO's route stays
            link.vehicle.changeTarget(ego, self.destination)

    def _lengths(self, vtypes: list[str]) -> np.ndarray:
        """(A,) lengths [m] of agents of vehicle types `vtypes`, each type looked up once per run."""
        missing = sorted(set(vtypes).difference(self._length))
        if missing:
            self._length.update(zip(missing, self.types.sizes(np.array(missing))[:, 0].tolist(), strict=True))
        return np.array([self._length[t] for t in vtypes], dtype=np.float64)

    def _row_indices(self, ids: list[str], vtypes: list[str]) -> np.ndarray:
        """Rows of agents `ids`, new rows (type and size from their vehicle types) for those not seen before."""
        new = [(i, t) for i, t in zip(ids, vtypes, strict=True) if i not in self._rows]
        if new:
            kinds = np.array([t for _, t in new])
            self._types += list(self.types.agent_types(kinds))
            self._size = np.concatenate([self._size, self.types.sizes(kinds)])
            for agent_id, _ in new:
                self._rows[agent_id] = len(self._ids)
                self._ids.append(agent_id)
            grow = np.zeros((5, len(new), self._state.shape[2]))
            self._state = np.concatenate([self._state, grow], axis=1)
            self._valid = np.concatenate([self._valid, np.zeros((len(new), self._valid.shape[1]), bool)])
        return np.array([self._rows[i] for i in ids], dtype=np.int64)
