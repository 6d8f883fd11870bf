"""agents: controllers and policies that act on observations (true or estimated poses)."""

from lmkf_gym.agents.estimate_follower import EstimateFollower
from lmkf_gym.agents.random_agent import RandomAgent
from lmkf_gym.agents.waypoint_follower import WaypointFollower

__all__ = ["EstimateFollower", "PPOPolicy", "RandomAgent", "WaypointFollower"]


def __getattr__(name):
    if name == "PPOPolicy":   # lazy: the rl extra (stable-baselines3, torch) is optional
        from lmkf_gym.agents.ppo_policy import PPOPolicy
        return PPOPolicy
    raise AttributeError(f"module 'lmkf_gym.agents' has no attribute {name!r}")
