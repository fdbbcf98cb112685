"""The agent models a closed loop can run with, and `open_agents`, which starts one for a scenario."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from gendrive.control.vehicle import VehicleParameters
from gendrive.data.scenario import Scenario
from gendrive.sim.agents.idm_agents import IDMAgents
from gendrive.sim.agents.sumo_agents import SumoAgents, SumoAgentsConfig

#: how the other agents move: their log, reactive IDM agents, or SUMO
AGENT_MODELS = ("log", "idm", "sumo")


@contextmanager
def open_agents(
    model: str,
    scenario: Scenario,
    vehicle: VehicleParameters,
    sumo_roots: tuple[str, ...] = (),
    sumo_backend: str = "auto",
) -> Iterator[IDMAgents | SumoAgents | None]:
    """The agents of one run of `scenario` (None: they replay the log); SUMO is ended on leaving the block.

    Args:
        model: one of `AGENT_MODELS`.
        scenario: the scenario simulated.
        vehicle: the simulated ego's geometry (SUMO's ego vehicle takes it).
        sumo_roots: folders a synthetic scenario's SUMO files are found under (`sumo` only).
        sumo_backend: how SUMO is driven (`sumo` only): one of `SUMO_BACKENDS`.
    """
    if model == "log":
        yield None
    elif model == "idm":
        yield IDMAgents(scenario)
    elif model == "sumo":
        agents = SumoAgents(scenario, sumo_roots, vehicle, SumoAgentsConfig(backend=sumo_backend))
        try:
            yield agents
        finally:
            agents.close()
    else:
        raise ValueError(f"agents must be one of {', '.join(AGENT_MODELS)}, got {model!r}")
