"""The learner's settings (the run configuration's ``learning`` section). Defaults are the paper's."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

Schedule = Literal["episode", "step"]


class LearningConfig(BaseModel):
    """Everything an agent's learner needs besides its id and seed. Defaults are the paper's."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    schedule: Schedule = Field("episode", description="training schedule: episode, the reference code's batch updates after each episode; step, the paper's eqs. (1)-(6), a consensus round per step")
    hidden: int = Field(30, ge=1, description="width of both hidden layers of every network")
    actor_lr: float = Field(0.001, gt=0, description="Adam learning rate of the actor")
    critic_lr: float = Field(0.01, gt=0, description="Adam learning rate of the critic")
    reward_lr: float = Field(0.01, gt=0, description="Adam learning rate of the reward network")
    gamma: float = Field(0.95, ge=0, lt=1, description="discount factor")
    reward_steps: int = Field(100, ge=1, description="episode schedule: full-batch reward-net steps per episode")
    critic_steps: int = Field(100, ge=1, description="episode schedule: critic steps max(critic_steps - e, 1)")
    actor_steps: int = Field(10, ge=1, description="episode schedule: actor steps max(actor_steps - e // 10, 1)")
    epsilon_start: float = Field(0.5, ge=0, le=1, description="exploration: epsilon = epsilon_start / (e + 1) for the first epsilon_episodes episodes")
    epsilon_episodes: int = Field(10, ge=0, description="exploration: episodes of the decaying epsilon")
    epsilon_final: float = Field(0.01, ge=0, le=1, description="exploration: epsilon after the first epsilon_episodes episodes")
