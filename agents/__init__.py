"""agents: controllers and policies that act on observations (true or estimated poses).

:class:`PPOPolicy` loads a trained policy; it needs the ``rl`` extra (stable-baselines3, torch)
only when a policy is loaded.
"""

from lmkf_gym.agents.estimate_follower import EstimateFollower
from lmkf_gym.agents.frontier_explorer import FrontierExplorer
from lmkf_gym.agents.info_greedy import InfoGreedyExplorer
from lmkf_gym.agents.ppo_policy import PPOPolicy
from lmkf_gym.agents.random_agent import RandomAgent
from lmkf_gym.agents.waypoint_follower import WaypointFollower

__all__ = ["EstimateFollower", "FrontierExplorer", "InfoGreedyExplorer", "PPOPolicy", "RandomAgent", "WaypointFollower"]
