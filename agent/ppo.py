"""The ``ppo`` learner: the paper's networked actor-critic structure with the update the field uses.

What stays the paper's (section III; :mod:`agent.paper`): every agent has its own actor on its
own observation, not shared (unless the run shares it, :mod:`agent.sharing`), and a critic and a
reward network on the world's state, which it averages with its neighbours (eq. 4, or the
aggregator in force) in two consensus rounds per update; the reward network estimates the
team-average reward, so the critic and actor of a cooperative agent learn the team's objective from
the agent's own reward alone. What is PPO's (Schulman et al. 2017, with the details of Huang et al.,
"The 37 Implementation Details of PPO", 2022, as CleanRL's ``ppo.py`` and
``ppo_continuous_action.py`` have them): one update per round of B copies of the world
(:mod:`environment.batch`), in this order:

1. the reward network fits the agent's public objective at the states after each step,
   ``r_hat(s_{t+1}) ~ r_{t+1}``, in minibatch epochs; consensus round on it;
2. advantages by GAE(lambda) (Schulman et al. 2016) on the estimated team reward ``r_hat`` (an
   adversary: on its own objective), with the critic before this update; returns = advantages +
   values; a copy's episode ends where its step budget does (``bootstrap`` off, the default) or
   bootstraps from its last state's value;
3. the critic fits the returns in minibatch epochs;
4. the actor takes clipped-surrogate epochs over minibatches, advantages normalised per
   minibatch, with an entropy bonus;
5. consensus round on the critic, and on the actor where the run shares it (:mod:`agent.sharing`):
   the actor's advantages are the critic's before step 3, so the round may follow its epochs.

The critic and reward network learn standardised targets, the statistics part of the network
(:class:`Standardise`), and every network's step clips its gradient norm.

Networks: Dense(hidden, tanh) -> Dense(hidden, tanh) -> output, orthogonal initialisation (gain
sqrt 2, the actor's output 0.01, the critic's and reward network's 1), Adam with eps 1e-5. On
Box actions the actor is a diagonal Gaussian with a state-independent log standard deviation;
the world gets the action clipped to its Box, the learner the action as drawn.

What a kind does (:mod:`agent.behaviours`) is the same as under the paper learner, from the same
code (:class:`agent.base.Learner`, which both learners are): its objectives
(:meth:`agent.base.Learner.objectives`), whether it averages, what it publishes, whether it trains
its shared networks and whether its actor has a private critic.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from consensus_swarm.agent.base import AGENT_STREAM, Learner
from consensus_swarm.agent.behaviours import KINDS
from consensus_swarm.agent.networks import get_params
from consensus_swarm.agent.optim import Adam
from consensus_swarm.agent.policy import BatchPolicy
from consensus_swarm.agent.rounds import ConsensusRound
from consensus_swarm.agent.settings import PPOConfig
from consensus_swarm.environment.batch import BatchTrajectory
from consensus_swarm.environment.world import Spaces
from consensus_swarm.runtime import watchdog

ADAM_EPS = 1e-5  # CleanRL's (and the 37 details', no. 3)
LOG_2PI = math.log(2 * math.pi)


def ppo_mlp(in_dim: int, hidden: int, out_dim: int, out_gain: float, generator: torch.Generator) -> nn.Sequential:
    """Input -> Dense(hidden, tanh) -> Dense(hidden, tanh) -> Dense(out_dim): orthogonal weights
    (gain sqrt 2, the output ``out_gain``), zero biases (the 37 details, no. 2). Its tensors are
    named as :func:`agent.networks.mlp`'s, so consensus and the faulty kind's file treat both alike."""
    net = nn.Sequential(nn.Linear(in_dim, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(), nn.Linear(hidden, out_dim))
    with torch.no_grad():
        for layer, gain in zip((m for m in net if isinstance(m, nn.Linear)), (math.sqrt(2), math.sqrt(2), out_gain)):
            nn.init.orthogonal_(layer.weight, gain=gain, generator=generator)
            layer.bias.zero_()
    return net


class Standardise(nn.Module):
    """The output layer of a network that learns standardised targets (PopArt, van Hasselt et al.
    2016): it maps the network's output y to ``y * std + mean``, in the targets' units. The running
    statistics are buffers of the network, so they travel and are averaged with its weights: after
    consensus every agent's network is one function in one set of units. ``rescale`` moves them to
    new targets and changes the last Dense layer so that the network's outputs stay what they were
    (PopArt's "preserving outputs")."""

    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(1))
        self.register_buffer("mean_sq", torch.ones(1))
        self.register_buffer("count", torch.zeros(1))

    def std(self) -> torch.Tensor:
        return (self.mean_sq - self.mean * self.mean).clamp_min(1e-4).sqrt()

    def forward(self, y: torch.Tensor) -> torch.Tensor:
        return y * self.std() + self.mean

    @torch.no_grad()
    def rescale(self, last: nn.Linear, targets: torch.Tensor, rate: float) -> None:
        """Fold the targets into the statistics at ``max(1 / (k + 1), rate)`` (k: updates so far)."""
        old_mean, old_std = self.mean.clone(), self.std()
        w = max(1.0 / (float(self.count) + 1.0), rate)
        self.mean.mul_(1 - w).add_(w * targets.mean())
        self.mean_sq.mul_(1 - w).add_(w * (targets * targets).mean())
        self.count.add_(1.0)
        new_std = self.std()
        last.weight.mul_(old_std / new_std)
        last.bias.mul_(old_std).add_(old_mean - self.mean).div_(new_std)

    def standardised(self, targets: torch.Tensor) -> torch.Tensor:
        return (targets - self.mean) / self.std()


class ValueNet(nn.Sequential):
    """A critic or reward network: :func:`ppo_mlp`'s layers with one output, then, where it learns
    standardised targets, a :class:`Standardise` (its tensors named as the layers' positions, as
    every network's that consensus averages)."""

    def statistics(self) -> Standardise | None:
        """Its standardised output (None: it has none)."""
        return next((m for m in self if isinstance(m, Standardise)), None)

    def last(self) -> nn.Linear:
        """Its last Dense layer (the one :meth:`Standardise.rescale` changes with the statistics)."""
        return [m for m in self if isinstance(m, nn.Linear)][-1]

    def body(self) -> nn.Module:
        """The network before its standardised output, sharing its layers (itself without one)."""
        return self if self.statistics() is None else nn.Sequential(*(m for m in self if not isinstance(m, Standardise)))


def value_net(in_dim: int, hidden: int, normalise: bool, generator: torch.Generator) -> ValueNet:
    """A critic or reward network: :func:`ppo_mlp` with one output, standardised with ``normalise``."""
    net = ValueNet(*ppo_mlp(in_dim, hidden, 1, 1.0, generator))
    if normalise:
        net.append(Standardise())
    return net


def gae(rewards: np.ndarray, values: np.ndarray, lengths: np.ndarray, terminals: np.ndarray, gamma: float,
        lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Generalised advantage estimation over B copies (Schulman et al. 2016, eq. 16).

    ``rewards`` (T, B) r_{t+1}; ``values`` (T+1, B) V(s_0..s_T); copy b's episode has ``lengths[b]``
    steps and ends at its last one, bootstrapping from V(s_L) unless it is one of ``terminals``.
    ``delta_t = r_{t+1} + gamma V(s_{t+1}) - V(s_t)``, ``A_t = delta_t + gamma lambda A_{t+1}``
    within the episode. Returns (advantages, returns = advantages + V(s_t)), zero past the end."""
    T = len(rewards)
    steps = np.arange(T)[:, None]
    alive = steps < lengths[None, :]
    last = steps == (lengths[None, :] - 1)
    bootstrap = np.where(last, ~terminals[None, :], True) & alive
    delta = np.where(alive, rewards + gamma * values[1:] * bootstrap - values[:-1], 0.0)
    advantages = np.zeros_like(delta)
    acc = np.zeros(rewards.shape[1])
    for t in range(T - 1, -1, -1):
        acc = delta[t] + gamma * lam * np.where(alive[t] & ~last[t], acc, 0.0)
        advantages[t] = acc
    return advantages, np.where(alive, advantages + values[:-1], 0.0)


def clip_grad(net_params, max_norm: float) -> None:
    torch.nn.utils.clip_grad_norm_(net_params, max_norm)


class PPOLearner(Learner):
    """Agent ``agent_id``'s ``ppo`` learner (module docstring). Its consensus, publishing,
    detection, objectives and checkpoints are :class:`~agent.base.Learner`'s."""

    activation = "tanh"

    def __init__(self, agent_id: int, n_agents: int, ppo: PPOConfig, rounds: int | None = None, **kwargs) -> None:
        """``ppo``: its settings (the run configuration's ``ppo`` section); ``rounds``: the run's rounds
        (episodes), which ``ppo.anneal`` decays the learning rates over; ``kwargs``: :class:`agent.base.Learner`'s."""
        self.ppo = ppo
        self.rounds = rounds
        if ppo.anneal and not rounds:
            raise ValueError("ppo.anneal needs the run's number of rounds")
        super().__init__(agent_id, n_agents, **kwargs)
        shuffle = np.random.SeedSequence([kwargs["seed"], AGENT_STREAM, agent_id]).spawn(4)[3]
        self.shuffle_rng = np.random.default_rng(shuffle)  # minibatches: never on the wire
        self.predicted_rewards = np.zeros(0)
        self._objective = 0.0

    def _make_networks(self, spaces: Spaces, gen: torch.Generator) -> None:
        p, own = self.ppo, spaces.of(self.id)  # (its actor: its own observation and action space)
        self.actor = ppo_mlp(self.actor_inputs(own.observation), p.hidden, own.actions, 0.01, gen)
        self.log_std = nn.Parameter(torch.full((own.actions,), float(p.log_std))) if own.continuous else None
        self.critic = value_net(spaces.state, p.hidden, p.normalise, gen)
        self.reward_net = value_net(spaces.state, p.hidden, p.normalise, gen)
        actor_params = list(self.actor.parameters()) + ([self.log_std] if self.log_std is not None else [])
        self.actor_opt = Adam(actor_params, lr=p.actor_lr, eps=ADAM_EPS)
        self.critic_opt = self._critic_optimiser(self.critic)
        self.reward_opt = Adam(self.reward_net.parameters(), lr=p.reward_lr, eps=ADAM_EPS)

    def _critic_optimiser(self, critic: nn.Module) -> Adam:
        return Adam(critic.parameters(), lr=self.ppo.critic_lr, eps=ADAM_EPS)

    # ------------------------------------------------------------------ acting
    def actor_params(self) -> dict[str, np.ndarray]:
        """What the environment needs of the actor to act for this agent (an ``Actor`` message's params)."""
        params = get_params(self.actor)
        if self.log_std is not None:
            params["log_std"] = self.log_std.detach().numpy().astype(np.float32, copy=True)
        return params

    def _set_actor(self, params) -> None:
        """Load an actor (a consensus of actors): its layers, and on Box actions its ``log_std``."""
        params = dict(params)
        log_std = params.pop("log_std", None)
        super()._set_actor(params)
        if self.log_std is not None:
            with torch.no_grad():
                self.log_std.copy_(torch.from_numpy(np.ascontiguousarray(log_std, dtype=np.float32)))

    def batch_policy(self, rng: np.random.Generator | None = None) -> BatchPolicy:
        """The actor as the numpy policy that acts on every copy at once, drawing from ``rng``
        (the agent's own stream, by default)."""
        return BatchPolicy(self.actor_params(), self.rng if rng is None else rng, self.spaces.of(self.id).continuous,
                           self.index())

    def note_rollout(self, trajectory: BatchTrajectory) -> None:
        """(The round's entropy is measured on its samples during the actor's update.)"""

    def _distribution(self, obs: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(log pi(a | o), entropy of pi(. | o)) per sample."""
        out = self.actor(obs)
        if self.log_std is None:
            logp_all = F.log_softmax(out, dim=-1)
            logp = logp_all.gather(1, actions.unsqueeze(-1)).squeeze(-1)
            return logp, -(logp_all.exp() * logp_all).sum(-1)
        log_std = self.log_std.expand_as(out)
        z = (actions - out) / log_std.exp()
        logp = (-0.5 * z * z - log_std - 0.5 * LOG_2PI).sum(-1)
        return logp, (0.5 + 0.5 * LOG_2PI + log_std).sum(-1)

    # ------------------------------------------------------------------ update
    def _minibatches(self, n: int, epochs: int):
        """``epochs`` shuffled passes over n samples, each in ``minibatches`` parts."""
        for _ in range(epochs):
            order = self.shuffle_rng.permutation(n)
            yield from np.array_split(order, min(self.ppo.minibatches, n))

    def _step(self, opt: Adam, params, loss: torch.Tensor, counter: str) -> None:
        watchdog.tick()
        opt.zero_grad()
        loss.backward()
        clip_grad(params, self.ppo.max_grad_norm)
        opt.step()
        self.update_counts[counter] += 1
        self.losses[counter].append(float(loss.detach()))

    def _values(self, critic: nn.Module, states: torch.Tensor) -> np.ndarray:
        with torch.no_grad():
            return critic(states).squeeze(-1).numpy().astype(np.float64)

    def _fit_values(self, net: ValueNet, opt: Adam, inputs: torch.Tensor, targets: np.ndarray, epochs: int,
                    counter: str) -> None:
        """Minibatch epochs of ``0.5 (f(x) - y)^2`` on standardised targets where the network has a
        standardised output (its statistics first take in the targets), else on the targets."""
        y = torch.from_numpy(np.asarray(targets, dtype=np.float32))
        body, statistics = net.body(), net.statistics()
        if statistics is not None:
            statistics.rescale(net.last(), y, self.ppo.norm_rate)
            y = statistics.standardised(y)
        for mb in self._minibatches(len(y), epochs):
            idx = torch.from_numpy(mb)
            self._step(opt, list(body.parameters()), 0.5 * F.mse_loss(body(inputs[idx]).squeeze(-1), y[idx]), counter)

    def learning_rates(self, episode: int) -> dict[str, float]:
        """Each network's learning rate in round ``episode``: the settings', or with ``anneal`` that
        times 1 - episode / rounds (CleanRL's ``anneal_lr``: the full rate in the first round, 1/E of
        it in the last)."""
        p = self.ppo
        scale = 1.0 - episode / self.rounds if p.anneal else 1.0
        return {"actor": p.actor_lr * scale, "critic": p.critic_lr * scale, "reward": p.reward_lr * scale}

    def _set_learning_rates(self, episode: int) -> None:
        rates = self.learning_rates(episode)
        optimisers = [(self.actor_opt, "actor"), (self.critic_opt, "critic"), (self.reward_opt, "reward")]
        if self.private_opt is not None:  # (the strategic kind's private critic)
            optimisers.append((self.private_opt, "critic"))
        for opt, net in optimisers:
            opt.lr = rates[net]

    def update(self, episode: int, t: BatchTrajectory) -> ConsensusRound:
        """One round's update (module docstring, steps 1-4) with its two consensus rounds."""
        p, kind = self.ppo, KINDS[self.behaviour]
        if p.anneal:
            self._set_learning_rates(episode)
        T, B = t.rewards.shape[:2]
        mask = t.mask()
        flat = mask.reshape(-1)  # the samples: (t, b) of every step within its copy's episode
        take = lambda x: x.reshape(T * B, *x.shape[2:])[flat]  # noqa: E731
        states = np.ascontiguousarray(t.states, dtype=np.float32)
        s = torch.from_numpy(take(states[:T]))
        s_next = torch.from_numpy(take(states[1:]))
        seen = s if t.observations is None else torch.from_numpy(take(np.ascontiguousarray(t.observations[:T], dtype=np.float32)))
        seen = self._seen(seen) if self.agent_index else seen
        own, public = self.objectives(t.positions[1:], t.rewards)  # (T, B) each
        own, public = np.where(mask, own, 0.0), np.where(mask, public, 0.0)
        self._objective = float(own.sum(axis=0).mean())

        # 1. Reward network: r_hat(s_{t+1}) ~ the public objective r_{t+1}; consensus round on it.
        if kind.trains_shared:
            self._fit_values(self.reward_net, self.reward_opt, s_next, take(public), p.reward_epochs, "reward")
        yield from self._consensus(("reward",), take(states[:T]))
        with torch.no_grad():
            r_hat = self.reward_net(torch.from_numpy(states[1:])).squeeze(-1).numpy().astype(np.float64)
        r_hat = np.where(mask, r_hat, 0.0)
        self.predicted_rewards = r_hat[:, 0]  # (copy 0's, beside its trajectory in the run's files)

        # 2. GAE on the estimated team reward (an adversary: its own objective), with the critics as they are.
        basis = r_hat if kind.objective == "team-estimate" else public
        ends = t.terminals if p.bootstrap else np.ones_like(t.terminals)  # (no bootstrap: every end is final)
        all_states = torch.from_numpy(states.reshape((T + 1) * B, -1))
        values = self._values(self.critic, all_states).reshape(T + 1, B)
        advantages, returns = gae(basis, values, t.lengths, ends, p.gamma, p.gae_lambda)
        if kind.private_critic:  # its actor's advantages from its private critic, on its own objective
            private_values = self._values(self.private_critic, all_states).reshape(T + 1, B)
            advantages, private_returns = gae(own, private_values, t.lengths, ends, p.gamma, p.gae_lambda)
            self._fit_values(self.private_critic, self.private_opt, s, take(private_returns), p.epochs, "critic")

        # 3. Critic: minibatch epochs on the normalised returns.
        if kind.trains_shared:
            self._fit_values(self.critic, self.critic_opt, s, take(returns), p.epochs, "critic")

        # 4. Actor: clipped surrogate, advantages normalised per minibatch, entropy bonus (its
        # advantages are the critic's before step 3, so the critic's round can come after it).
        if self.trains_actor():
            self._fit_actor(seen, take(advantages), take(t.actions))
        self._policy = None
        # 5. Consensus round on the critic, and on the actor where it is shared (agent.sharing).
        yield from self._consensus(("critic", "actor"), take(states[:T]), seen.numpy())

    def _fit_actor(self, seen: torch.Tensor, advantages: np.ndarray, actions: np.ndarray) -> None:
        """Step 4: clipped-surrogate epochs over minibatches of the round's samples."""
        p = self.ppo
        adv = torch.from_numpy(advantages.astype(np.float32))
        a = torch.from_numpy(actions.astype(np.float32 if self.log_std is not None else np.int64))
        params = list(self.actor.parameters()) + ([self.log_std] if self.log_std is not None else [])
        with torch.no_grad():
            old_logp, _ = self._distribution(seen, a)
        for mb in self._minibatches(len(adv), p.epochs):
            idx = torch.from_numpy(mb)
            logp, entropy = self._distribution(seen[idx], a[idx])
            ratio = (logp - old_logp[idx]).exp()
            g = adv[idx]
            g = (g - g.mean()) / (g.std(unbiased=True) + 1e-8) if len(idx) > 1 else g
            surrogate = torch.max(-g * ratio, -g * ratio.clamp(1 - p.clip, 1 + p.clip)).mean()
            self.entropies.append(float(entropy.mean().detach()))
            self._step(self.actor_opt, params, surrogate - p.entropy * entropy.mean(), "actor")

    def outcome(self, next_positions: np.ndarray, rewards: np.ndarray) -> dict:
        out = super().outcome(next_positions[:1], rewards[:1])
        out["objective"] = self._objective  # the mean over the copies of the episode's objective
        return out

    # ------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        return {**super().state_dict(), "log_std": None if self.log_std is None else self.log_std.detach().clone(),
                "shuffle_rng": self.shuffle_rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        if self.log_std is not None:
            with torch.no_grad():
                self.log_std.copy_(state["log_std"])
        self.shuffle_rng.bit_generator.state = state["shuffle_rng"]


__all__ = ["PPOLearner", "Standardise", "ValueNet", "gae", "ppo_mlp", "value_net"]
