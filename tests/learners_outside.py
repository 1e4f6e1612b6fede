"""A learner defined only here, outside the package, for ``--learner learners_outside:learner``
(tests put this folder on the path): what a contributor writes to add a learner without touching
the tool (docs/architecture.md, "Where a change goes").

``baseline``: one world per episode; after it the reward network fits the agent's public
objective and goes through a consensus round, the critic fits the discounted returns of the
estimated team reward (an adversary: of its own objective), and the actor takes policy-gradient
steps weighted by the returns less the critic's values, before a consensus round on the critic
(and the actor, where the run shares it). Its settings are the config's ``learner_options``,
validated by :class:`Settings`. Everything else (its seeds, behaviour, objectives, consensus,
diagnostics, report, checkpoints, its epsilon-greedy actions) is :class:`agent.base.Learner`'s."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from pydantic import BaseModel, ConfigDict, Field

from consensus_swarm.agent.base import Learner
from consensus_swarm.agent.behaviours import KINDS
from consensus_swarm.agent.learners import LearnerKind
from consensus_swarm.agent.networks import mlp
from consensus_swarm.agent.optim import Adam


class Settings(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    hidden: int = Field(8, ge=1, description="width of both hidden layers of every network")
    lr: float = Field(0.01, gt=0, description="Adam learning rate of every network")
    steps: int = Field(3, ge=1, description="full-batch steps of every network per episode")
    gamma: float = Field(0.9, ge=0, lt=1, description="discount factor")
    epsilon: float = Field(0.1, ge=0, le=1, description="probability of a uniform action")


class BaselineLearner(Learner):
    activation = "relu"  # (agent.networks.mlp's)

    def __init__(self, agent_id: int, n_agents: int, settings: Settings, **kwargs) -> None:
        self.settings = settings
        super().__init__(agent_id, n_agents, **kwargs)

    def _make_networks(self, spaces, gen: torch.Generator) -> None:
        s, own = self.settings, spaces.of(self.id)
        self.actor = mlp(self.actor_inputs(own.observation), s.hidden, own.actions, gen)
        self.critic = mlp(spaces.state, s.hidden, 1, gen)
        self.reward_net = mlp(spaces.state, s.hidden, 1, gen)
        self.actor_opt = Adam(self.actor.parameters(), lr=s.lr)
        self.critic_opt = self._critic_optimiser(self.critic)
        self.reward_opt = Adam(self.reward_net.parameters(), lr=s.lr)

    def _critic_optimiser(self, critic: torch.nn.Module) -> Adam:
        return Adam(critic.parameters(), lr=self.settings.lr)

    def exploration(self, episode: int) -> float:
        return self.settings.epsilon

    def note_rollout(self, trajectory) -> None:
        for obs in trajectory.seen[:-1]:
            self.note_entropy(obs)

    def _steps(self, opt: Adam, loss_fn, counter: str) -> None:
        for _ in range(self.settings.steps):
            opt.zero_grad()
            loss = loss_fn()
            loss.backward()
            opt.step()
            self.update_counts[counter] += 1
            self.losses[counter].append(float(loss.detach()))

    def update(self, episode: int, t):
        kind, T = KINDS[self.behaviour], len(t.actions)
        s = torch.from_numpy(np.ascontiguousarray(t.states[:T], dtype=np.float32))
        seen = s if t.observations is None else torch.from_numpy(np.ascontiguousarray(t.observations[:T], dtype=np.float32))
        seen = self._seen(seen) if self.agent_index else seen
        a = torch.from_numpy(np.asarray(t.actions, dtype=np.int64))
        own, public = self.objectives(t.positions[1:], t.rewards)
        if kind.trains_shared:
            r = torch.from_numpy(np.asarray(public, dtype=np.float32)).unsqueeze(-1)
            self._steps(self.reward_opt, lambda: F.mse_loss(self.reward_net(s), r), "reward")
        yield from self._consensus(("reward",), t.states[:T])
        self.predicted_rewards = self.predict_rewards(s.numpy())
        basis = self.predicted_rewards if kind.objective == "team-estimate" else own
        returns = np.zeros(T)
        acc = 0.0
        for k in range(T - 1, -1, -1):
            acc = float(basis[k]) + self.settings.gamma * acc
            returns[k] = acc
        g = torch.from_numpy(returns.astype(np.float32)).unsqueeze(-1)
        with torch.no_grad():
            advantage = (g - self.critic(s)).squeeze(-1)
        if kind.trains_shared:
            self._steps(self.critic_opt, lambda: F.mse_loss(self.critic(s), g), "critic")
        if self.trains_actor():
            self._steps(self.actor_opt, lambda: -(advantage * F.log_softmax(self.actor(seen), dim=-1).gather(
                1, a.unsqueeze(-1)).squeeze(-1)).mean(), "actor")
        self._policy = None
        yield from self._consensus(("critic", "actor"), t.states[:T], seen.numpy())


def learner() -> LearnerKind:
    """``--learner learners_outside:learner``: the description the tool looks the learner up by."""
    return LearnerKind(name="baseline", settings=Settings, help="a policy gradient with the critic as baseline",
                       make=lambda cfg, settings, agent_id, common: BaselineLearner(agent_id, cfg.agents, settings, **common))


def not_a_learner() -> dict:
    """A factory that returns something else: refused in one line."""
    return {"name": "baseline"}
