"""Hyper-parameters of one agent's learner (REFERENCE.md, "Per-agent learner")."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

Schedule = Literal["episode", "step"]
Behaviour = Literal["cooperative", "malicious"]


class LearningConfig(BaseModel):
    """Everything the learner needs besides its id and seed. Defaults are the paper's."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    schedule: Schedule = Field("episode", description="episode: reference code's batch scheme; step: eqs. (1)-(6)")
    hidden: int = Field(30, ge=1, description="width of both hidden layers of every network")
    actor_lr: float = Field(0.001, gt=0, description="Adam learning rate of the actor")
    critic_lr: float = Field(0.01, gt=0, description="Adam learning rate of the critic")
    reward_lr: float = Field(0.01, gt=0, description="Adam learning rate of the reward network")
    gamma: float = Field(0.95, ge=0, lt=1, description="discount factor")
    reward_steps: int = Field(100, ge=1, description="episode schedule: full-batch reward-net steps per episode")
    critic_steps: int = Field(100, ge=1, description="episode schedule: critic steps max(critic_steps - e, 1)")
    actor_steps: int = Field(10, ge=1, description="episode schedule: actor steps max(actor_steps - e // 10, 1)")
    epsilon_start: float = Field(0.5, ge=0, le=1, description="exploration: epsilon = epsilon_start / (e + 1) ...")
    epsilon_episodes: int = Field(10, ge=0, description="... for episodes e < epsilon_episodes ...")
    epsilon_final: float = Field(0.01, ge=0, le=1, description="... then epsilon_final")
