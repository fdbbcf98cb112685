"""The other agents of a closed-loop run: log replay (`log`, nuPlan's CLS-NR) or reactive IDM agents (`idm`, CLS-R)."""

from gendrive.sim.agents.idm_agents import IDMAgents, IDMAgentsConfig
from gendrive.sim.agents.paths import AgentPaths, logged_paths

__all__ = ["AgentPaths", "IDMAgents", "IDMAgentsConfig", "logged_paths"]
