"""agents: controllers and policies that act on observations (true or estimated poses)."""

from lmkf_gym.agents.estimate_follower import EstimateFollower
from lmkf_gym.agents.random_agent import RandomAgent
from lmkf_gym.agents.waypoint_follower import WaypointFollower

__all__ = ["EstimateFollower", "RandomAgent", "WaypointFollower"]
