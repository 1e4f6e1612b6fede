"""The learner's settings (the run configuration's ``learning`` section). Defaults are the paper's."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

Schedule = Literal["episode", "step"]


class LearningConfig(BaseModel):
    """Everything an agent's learner needs besides its id and seed. Defaults are the paper's."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    schedule: Schedule = Field("episode", description="paper learner's training schedule (ppo: episode): episode, the "
                                                      "reference code's batch updates after each episode; step, the "
                                                      "paper's eqs. (1)-(6), a consensus round per step")
    hidden: int = Field(30, ge=1, description="paper learner: width of both hidden layers of every network")
    actor_lr: float = Field(0.001, gt=0, description="paper learner: Adam learning rate of the actor")
    critic_lr: float = Field(0.01, gt=0, description="paper learner: Adam learning rate of the critic")
    reward_lr: float = Field(0.01, gt=0, description="paper learner: Adam learning rate of the reward network")
    gamma: float = Field(0.95, ge=0, lt=1, description="paper learner: discount factor")
    reward_steps: int = Field(100, ge=1, description="paper learner, episode schedule: full-batch reward-net steps per "
                                                     "episode")
    critic_steps: int = Field(100, ge=1, description="paper learner, episode schedule: critic steps max(critic_steps - e, 1)")
    actor_steps: int = Field(10, ge=1, description="paper learner, episode schedule: actor steps max(actor_steps - e // 10, 1)")
    epsilon_start: float = Field(0.5, ge=0, le=1, description="paper learner's exploration: epsilon = epsilon_start / (e + 1) "
                                                              "for the first epsilon_episodes episodes")
    epsilon_episodes: int = Field(10, ge=0, description="paper learner's exploration: episodes of the decaying epsilon")
    epsilon_final: float = Field(0.01, ge=0, le=1, description="paper learner's exploration: epsilon after the first "
                                                               "epsilon_episodes episodes")


class PPOConfig(BaseModel):
    """The ``ppo`` learner's settings (the run configuration's ``ppo`` section; docs/algorithm.md,
    "The ppo learner"). Defaults follow CleanRL's ``ppo.py`` and JaxMARL's IPPO for MPE, as named."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    hidden: int = Field(64, ge=1, description="ppo: width of both hidden layers (tanh) of every network (CleanRL, MAPPO: 64)")
    actor_lr: float = Field(5e-4, gt=0, le=1, description="ppo: Adam learning rate of the actor (JaxMARL IPPO MPE: 2.5e-4 to "
                                                          "1e-3)")
    critic_lr: float = Field(1e-3, gt=0, le=1, description="ppo: Adam learning rate of the critic")
    reward_lr: float = Field(1e-3, gt=0, le=1, description="ppo: Adam learning rate of the reward network")
    gamma: float = Field(0.99, ge=0, lt=1, description="ppo: discount factor (CleanRL, MAPPO, JaxMARL: 0.99)")
    gae_lambda: float = Field(0.95, ge=0, le=1, description="ppo: lambda of GAE (Schulman et al. 2016; CleanRL, MAPPO: 0.95)")
    bootstrap: bool = Field(False, description="ppo: bootstrap from V(s_T) where a copy's step budget ends it (partial-episode "
                                               "bootstrapping, Pardo et al. 2018); off: that end is the episode's, as in "
                                               "MAPPO's MPE runs and CleanRL (these worlds' observations do not hold the time "
                                               "left)")
    clip: float = Field(0.2, gt=0, le=1, description="ppo: clipping range of the surrogate ratio (CleanRL, MAPPO: 0.2)")
    epochs: int = Field(4, ge=1, le=100, description="ppo: passes over the round's samples of the actor and critic (CleanRL, "
                                                     "JaxMARL: 4)")
    minibatches: int = Field(4, ge=1, le=1024, description="ppo: minibatches per epoch (CleanRL, JaxMARL: 4)")
    reward_epochs: int = Field(10, ge=1, le=100, description="ppo: passes of the reward network over the round's samples, in "
                                                             "minibatches (it starts each round where consensus left it: the "
                                                             "estimate the advantages use must fit)")
    entropy: float = Field(0.01, ge=0, le=1, description="ppo: weight of the entropy bonus (CleanRL, JaxMARL: 0.01)")
    max_grad_norm: float = Field(0.5, gt=0, description="ppo: gradient-norm clipping of every network's step (CleanRL, "
                                                        "JaxMARL: 0.5)")
    normalise: bool = Field(True, description="ppo: the critic and reward network learn standardised targets, their running "
                                              "mean and variance part of the network (PopArt, van Hasselt et al. 2016), so "
                                              "consensus averages them with it")
    norm_rate: float = Field(0.01, gt=0, le=1, description="ppo: the running statistics' rate: max(1/(k+1), rate) at the k-th "
                                                           "update")
    log_std: float = Field(0.0, ge=-5, le=2, description="ppo: initial log standard deviation of the Gaussian actor on Box "
                                                         "actions (CleanRL: 0)")
    anneal: bool = Field(False, description="ppo: every learning rate decays linearly over the run, lr x (1 - e / E) in round "
                                            "e of E (CleanRL's anneal_lr, on by default there); off: constant")
