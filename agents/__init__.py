"""agents: controllers and policies that act on observations (true or estimated poses)."""

from agents.estimate_follower import EstimateFollower
from agents.random_agent import RandomAgent
from agents.waypoint_follower import WaypointFollower

__all__ = ["EstimateFollower", "RandomAgent", "WaypointFollower"]
