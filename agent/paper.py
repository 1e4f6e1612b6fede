"""The paper's learner: one agent's actor-critic with consensus (the paper's section III;
docs/algorithm.md). What every learner shares (its seeds, behaviour, objectives, consensus rounds,
diagnostics, report and checkpoints) is :class:`agent.base.Learner`'s; this module gives the
paper's networks, its epsilon-greedy actions and its two schedules' updates.

Round structure per update (the same for every agent, so all agents stay in step):

* ``episode`` schedule: two rounds per episode, first the reward network, then the critic.
* ``step`` schedule: one round per environment step, reward network and critic together.

The actor joins the critic's round where the run shares it (``share``, :mod:`agent.sharing`: not
the paper's); a network the run does not share is left out of its round (:mod:`agent.rounds`).

What the agent learns from, whether it averages and what it publishes depend on its behaviour
(cooperative or an adversary kind, :mod:`agent.behaviours`); every kind runs the same rounds, so
all agents stay in step whatever they are.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from consensus_swarm.agent.base import Learner
from consensus_swarm.agent.behaviours import KINDS
from consensus_swarm.agent.networks import mlp
from consensus_swarm.agent.optim import Adam
from consensus_swarm.agent.rounds import ConsensusRound
from consensus_swarm.agent.settings import LearningConfig
from consensus_swarm.environment.world import Spaces
from consensus_swarm.runtime import watchdog


def epsilon(cfg: LearningConfig, episode: int) -> float:
    """Exploration rate of the reference code: ``0.5 / (e + 1)`` for ``e < 10``, then ``0.01``."""
    if episode < cfg.epsilon_episodes:
        return cfg.epsilon_start / (episode + 1)
    return cfg.epsilon_final


def critic_steps(cfg: LearningConfig, episode: int) -> int:
    """Episode schedule, step 5: ``max(100 - e, 1)`` full-batch critic steps."""
    return max(cfg.critic_steps - episode, 1)


def actor_steps(cfg: LearningConfig, episode: int) -> int:
    """Episode schedule, step 6: ``max(10 - e // 10, 1)`` full-batch actor steps."""
    return max(cfg.actor_steps - episode // 10, 1)


def discounted_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """``G_t = sum_{k >= t} gamma^(k-t) r_k`` over one episode (float64)."""
    out = np.empty(len(rewards), dtype=np.float64)
    acc = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        acc = float(rewards[t]) + gamma * acc
        out[t] = acc
    return out


def standardise(x: np.ndarray) -> np.ndarray:
    """Zero mean and unit standard deviation over the episode (a constant vector becomes zeros)."""
    std = x.std()
    centred = x - x.mean()
    return centred / std if std > 0 else centred


def td_error(reward: float, v_s: float, v_next: float, gamma: float, terminal: bool) -> float:
    """Eq. (1): ``delta_t = r_{t+1} + gamma V(s_{t+1}) - V(s_t)``, with ``V = 0`` past a terminal state."""
    return reward + (0.0 if terminal else gamma * v_next) - v_s


class PaperLearner(Learner):
    """Agent ``agent_id``'s paper learner: its actor (softmax over discrete actions, epsilon-greedy),
    critic and reward network (:func:`agent.networks.mlp`), trained on the episode schedule
    (:meth:`episode_update`) or the step schedule (:meth:`step_update`) of ``cfg``.

    A ``strategic`` agent also has a private critic (created, as a copy of its critic, when it
    turns strategic): its actor learns from that one, while the critic it publishes is trained
    on the negated team reward."""

    activation = "relu"  # of its networks' hidden layers (agent.networks.mlp)

    def __init__(self, agent_id: int, n_agents: int, cfg: LearningConfig, **kwargs) -> None:
        """``cfg``: its settings (the run configuration's ``learning`` section); ``kwargs``: :class:`agent.base.Learner`'s."""
        self.cfg = cfg
        super().__init__(agent_id, n_agents, **kwargs)

    def _make_networks(self, spaces: Spaces, gen: torch.Generator) -> None:
        """The actor on the agent's observation, the critic and reward network on the world's state."""
        cfg, own = self.cfg, spaces.of(self.id)  # (its actor: its own observation and action count)
        self.actor = mlp(self.actor_inputs(own.observation), cfg.hidden, own.actions, gen)
        self.critic = mlp(spaces.state, cfg.hidden, 1, gen)
        self.reward_net = mlp(spaces.state, cfg.hidden, 1, gen)
        self.actor_opt = Adam(self.actor.parameters(), lr=cfg.actor_lr)
        self.critic_opt = self._critic_optimiser(self.critic)
        self.reward_opt = Adam(self.reward_net.parameters(), lr=cfg.reward_lr)

    def _critic_optimiser(self, critic: torch.nn.Module) -> Adam:
        return Adam(critic.parameters(), lr=self.cfg.critic_lr)

    # ------------------------------------------------------------------ acting
    def exploration(self, episode: int) -> float:
        return epsilon(self.cfg, episode)

    def learns_every_step(self) -> bool:
        return self.cfg.schedule == "step"

    # -------------------------------------------------------- episode schedule
    def _fit(self, opt: Adam, loss_fn, steps: int, counter: str) -> None:
        """``steps`` Adam steps on ``loss_fn``; each step's loss goes to the episode's diagnostics."""
        losses = self.losses[counter]
        for _ in range(steps):
            watchdog.tick()  # (a swarm child's heartbeat: runtime/watchdog.py)
            opt.zero_grad()
            loss = loss_fn()
            loss.backward()
            opt.step()
            self.update_counts[counter] += 1
            losses.append(float(loss.detach()))

    def note_rollout(self, trajectory) -> None:
        """The diagnostics of the states the actor acted on in an environment rollout."""
        for obs in trajectory.seen[:-1]:  # s_0..s_{T-1}
            self.note_entropy(obs)

    def update(self, episode: int, trajectory) -> ConsensusRound:
        """The learner's update after an environment rollout (the episode schedule's, steps 1-7)."""
        t = trajectory
        return self.episode_update(episode, t.states, t.positions, t.actions, t.rewards, t.observations)

    def episode_update(
        self, episode: int, states: np.ndarray, positions: np.ndarray, actions: np.ndarray, rewards: np.ndarray,
        observations: np.ndarray | None = None,
    ) -> ConsensusRound:
        """The reference code's per-episode update (docs/algorithm.md, schedule "episode", steps 1-7).

        ``states``: the world's states s_0..s_T, (T+1, state), the critic's and reward network's
        input; ``positions``: the agents' positions s_0..s_T; ``actions``: this agent's
        a_0..a_{T-1}; ``rewards``: every agent's r_1..r_T, (T, N); ``observations``: what its
        actor saw, (T+1, obs), or None when that is the state (the grid). Sets
        ``self.predicted_rewards`` to r_hat(s_t).
        """
        cfg, kind = self.cfg, KINDS[self.behaviour]
        T = len(actions)
        s = torch.from_numpy(np.ascontiguousarray(states[:T], dtype=np.float32))
        s_final = torch.from_numpy(np.ascontiguousarray(states[T:], dtype=np.float32))
        seen = s if observations is None else torch.from_numpy(np.ascontiguousarray(observations[:T], dtype=np.float32))
        seen = self._seen(seen) if self.agent_index else seen
        a = torch.from_numpy(np.asarray(actions, dtype=np.int64))
        own, public = self.objectives(positions[1:], rewards)

        # 1. Reward network: MSE of r_hat(s_t) against r_{t+1} (eq. 5 as full-batch Adam steps).
        if kind.trains_shared:
            r = torch.from_numpy(np.asarray(public, dtype=np.float32)).unsqueeze(-1)
            self._fit(self.reward_opt, lambda: F.mse_loss(self.reward_net(s), r), cfg.reward_steps, "reward")
        # 2. Consensus on lambda (eq. 4).
        yield from self._consensus(("reward",), states[:T])
        # 3. Returns of the estimated team reward, standardised; an adversary uses its own objective.
        self.predicted_rewards = self.predict_rewards(s.numpy())
        basis = self.predicted_rewards if kind.objective == "team-estimate" else own
        # 4. Targets y_t = G_t + gamma^(T-t) V(s_T) and advantages delta_t = y_t - V(s_t), on the
        # critic the actor learns from (a strategic agent's private one).
        critic, opt = (self.private_critic, self.private_opt) if kind.private_critic else (self.critic, self.critic_opt)
        y, delta = self._critic_targets(critic, s, s_final, basis)
        # 5. Critic: max(100 - e, 1) steps of MSE to y (eq. 6 as full-batch Adam steps).
        if kind.trains_shared:
            self._fit(opt, lambda: F.mse_loss(critic(s), y), critic_steps(cfg, episode), "critic")
        # 6. Actor: max(10 - e // 10, 1) steps of delta-weighted cross-entropy on the actions taken.
        def actor_loss() -> torch.Tensor:
            logp = F.log_softmax(self.actor(seen), dim=-1).gather(1, a.unsqueeze(-1)).squeeze(-1)
            return -(delta * logp).mean()

        if self.trains_actor():
            self._fit(self.actor_opt, actor_loss, actor_steps(cfg, episode), "actor")
        self._policy = None
        if kind.private_critic:  # the critic it publishes learns its public objective
            y_public, _ = self._critic_targets(self.critic, s, s_final, public)
            self._fit(self.critic_opt, lambda: F.mse_loss(self.critic(s), y_public), critic_steps(cfg, episode), "critic")
        # 7. Consensus on v (eq. 4), and on the actor where it is shared (not in the paper: agent.sharing).
        yield from self._consensus(("critic", "actor"), states[:T], seen.numpy())

    def _critic_targets(
        self, critic: torch.nn.Module, s: torch.Tensor, s_final: torch.Tensor, basis: np.ndarray
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Steps 3-4: G_t standardised, ``y_t = G_t + gamma^(T-t) V(s_T)``, ``delta_t = y_t - V(s_t)``."""
        T = len(basis)
        g = standardise(discounted_returns(np.asarray(basis, dtype=np.float64), self.cfg.gamma))
        with torch.no_grad():
            v_final = float(critic(s_final).squeeze())
            discount = self.cfg.gamma ** (T - np.arange(T, dtype=np.float64))
            y = torch.from_numpy((g + discount * v_final).astype(np.float32)).unsqueeze(-1)
            delta = (y - critic(s)).squeeze(-1)
        return y, delta

    # ----------------------------------------------------------- step schedule
    def step_update(
        self, obs: np.ndarray, action: int, rewards: np.ndarray, next_positions: np.ndarray, next_obs: np.ndarray,
        terminal: bool, own: np.ndarray | None = None,
    ) -> ConsensusRound:
        """One step of the paper's eqs. (1)-(6) (Zhang et al.'s online algorithm), then eq. (4).

        ``obs``, ``next_obs``: the world's states s_t and s_{t+1} (the critic's input); ``own``:
        what the actor saw at s_t (None: ``obs``, the grid's); ``rewards``: every agent's r_{t+1},
        (N,); ``next_positions``: the positions s_{t+1}. Sets ``self.predicted_reward`` to r_hat(s_t),
        the estimate the actor's TD error used.
        """
        gamma, kind = self.cfg.gamma, KINDS[self.behaviour]
        s = torch.from_numpy(np.asarray(obs, dtype=np.float32)).unsqueeze(0)
        s_next = torch.from_numpy(np.asarray(next_obs, dtype=np.float32)).unsqueeze(0)
        seen = s if own is None else torch.from_numpy(np.asarray(own, dtype=np.float32)).unsqueeze(0)
        seen = self._seen(seen) if self.agent_index else seen
        with torch.no_grad():
            v_s = float(self.critic(s).squeeze())
            v_next = float(self.critic(s_next).squeeze())
            r_hat = float(self.reward_net(s).squeeze())
        self.predicted_reward = r_hat
        reward = float(self.objective(np.asarray(next_positions)[None], np.asarray(rewards)[None])[0])
        a = torch.tensor([action], dtype=torch.int64)
        # Eq. (1) with the agent's own reward; the actor's TD error uses the team estimate r_hat,
        # except for an adversary, which follows its own objective.
        delta = td_error(reward, v_s, v_next, gamma, terminal)
        actor_delta = td_error(r_hat, v_s, v_next, gamma, terminal) if kind.objective == "team-estimate" else delta
        public = reward
        if kind.private_critic:  # own TD error on the private critic; the shared nets learn the public objective
            with torch.no_grad():
                vp_s = float(self.private_critic(s).squeeze())
                vp_next = float(self.private_critic(s_next).squeeze())
            actor_delta = td_error(reward, vp_s, vp_next, gamma, terminal)
            target_p = torch.tensor([[vp_s + actor_delta]], dtype=torch.float32)
            self._fit(self.private_opt, lambda: F.mse_loss(self.private_critic(s), target_p), 1, "critic")
            public = float(self._negated_team_reward(np.asarray(rewards)[None])[0])
            delta = td_error(public, v_s, v_next, gamma, terminal)
        if kind.trains_shared:
            target = torch.tensor([[v_s + delta]], dtype=torch.float32)
            r = torch.tensor([[public]], dtype=torch.float32)
            # Eq. (6): v~ = v + alpha delta grad V(s_t)  (one Adam step on the squared TD error).
            self._fit(self.critic_opt, lambda: F.mse_loss(self.critic(s), target), 1, "critic")
            # Eq. (5): lambda~ = lambda + alpha (r - r_hat) grad r_hat  (one Adam step).
            self._fit(self.reward_opt, lambda: F.mse_loss(self.reward_net(s), r), 1, "reward")
        # Policy gradient step: theta <- theta + alpha_theta delta~ grad log pi(a_t | s_t).
        if self.trains_actor():
            self._fit(
                self.actor_opt,
                lambda: -actor_delta * F.log_softmax(self.actor(seen), dim=-1).gather(1, a.unsqueeze(-1)).sum(),
                1,
                "actor",
            )
        self._policy = None
        # Eq. (4) on lambda~ and v~ together (and the actor where it is shared).
        yield from self._consensus(("reward", "critic", "actor"), np.asarray(obs)[None], seen.numpy())
