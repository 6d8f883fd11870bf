"""agents: controllers and policies that act on observations (true or estimated poses)."""

from agents.waypoint_follower import WaypointFollower

__all__ = ["WaypointFollower"]
