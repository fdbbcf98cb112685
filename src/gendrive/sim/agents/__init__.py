"""The other agents of a closed-loop run: log replay (`log`, nuPlan's CLS-NR), reactive IDM agents (`idm`, CLS-R)
or SUMO in the loop (`sumo`, CLS-R (SUMO), for `gendrive data synth` scenarios); `open_agents` starts either."""

from gendrive.sim.agents.idm_agents import IDMAgents, IDMAgentsConfig
from gendrive.sim.agents.modes import AGENT_MODELS, open_agents
from gendrive.sim.agents.paths import AgentPaths, logged_paths
from gendrive.sim.agents.sumo_agents import SumoAgents, SumoAgentsConfig, sumo_files
from gendrive.sim.agents.sumo_link import SUMO_BACKENDS

__all__ = [
    "AGENT_MODELS",
    "SUMO_BACKENDS",
    "AgentPaths",
    "IDMAgents",
    "IDMAgentsConfig",
    "SumoAgents",
    "SumoAgentsConfig",
    "logged_paths",
    "open_agents",
    "sumo_files",
]
