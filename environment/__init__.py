"""The grid world: dynamics, immediate rewards and the PettingZoo wrapper."""

from environment.grid import GridWorld, StepResult, manhattan_distance, observe
from environment.rewards import REWARDS, make_reward

__all__ = ["GridWorld", "StepResult", "manhattan_distance", "observe", "REWARDS", "make_reward"]
