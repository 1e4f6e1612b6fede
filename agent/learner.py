"""One agent's actor-critic learner with consensus (the paper's section III; docs/algorithm.md).

The learner does no I/O. Its updates are generators: at every consensus round they *yield* the
parameters the agent publishes (eq. 4's theta~_i) and are *sent back* the parameters received
from its neighbours, ``{j: Params}``. Whoever drives the generator moves the messages: the
in-process runner hands them over directly, the swarm's agent process carries them over Zenoh.
Both run exactly this code, so both give the same numbers.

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

import copy

import numpy as np
import torch
import torch.nn.functional as F

from agent.behaviours import KINDS, AdversarySettings, adversarial_reward, default_targets, team_reward_of
from agent.consensus import Params
from agent.detection import Detection, Suspicion
from agent.networks import mlp
from agent.optim import Adam
from agent.policy import Policy, layers_of
from agent.rounds import ConsensusRound, SharedNetworks, within_limit  # noqa: F401 - (within_limit: importable beside the learner that checks with it)
from agent.settings import LearningConfig
from agent.sharing import DEFAULT, indexed, networks
from environment.world import Spaces
from protocol.defence import Defence
from runtime import watchdog

AGENT_STREAM = 1  # SeedSequence stream of agents; the environment uses 0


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


class Learner(SharedNetworks):
    """Agent ``agent_id``'s actor, critic and reward network, its optimisers and random state.

    A ``strategic`` agent also has a private critic (created, as a copy of its critic, when it
    turns strategic): its actor learns from that one, while the critic it publishes is trained
    on the negated team reward."""

    activation = "relu"  # of its networks' hidden layers (agent.networks.mlp)

    def __init__(
        self,
        agent_id: int,
        n_agents: int,
        cfg: LearningConfig,
        *,
        seed: int,
        weights: np.ndarray,
        behaviour: str = "cooperative",
        adversary: AdversarySettings = AdversarySettings(),
        detection: Detection = Detection(),
        param_limit: float = 1e6,
        spaces: Spaces | None = None,
        share: str = DEFAULT,
        agent_index: bool = False,
    ) -> None:
        self.id = agent_id
        self.share = networks(share)  # the networks that go through consensus (agent.sharing)
        self.agent_index = agent_index  # its actor's input ends with a one-hot of its index
        self.param_limit = param_limit
        self.n_agents = n_agents
        self.cfg = cfg
        self.adversary = adversary
        seq = np.random.SeedSequence([seed, AGENT_STREAM, agent_id])
        init_seq, act_seq, noise_seq = seq.spawn(3)  # children by index: the first two do not depend on the third
        gen = torch.Generator().manual_seed(int(init_seq.generate_state(1, np.uint64)[0] >> 1))
        # the actor sees the agent's own observation, the critic and reward network the world's state
        # (on the grid both are the N scaled cells: N inputs, 5 actions)
        self.spaces = spaces or Spaces(agents=n_agents, actions=5, observation=n_agents, state=n_agents, shared=True)
        self._make_networks(self.spaces, gen)
        self.rng = np.random.default_rng(act_seq)
        self.noise_rng = np.random.default_rng(noise_seq)  # byzantine noise only: actions never see it
        self.weights = np.asarray(weights, dtype=np.float64)
        self.behaviours = ["cooperative"] * n_agents
        self.behaviour = "cooperative"
        self.private_critic: torch.nn.Module | None = None
        self.private_opt: Adam | None = None
        self.update_counts = {"reward": 0, "critic": 0, "actor": 0}
        self._policy: Policy | None = None  # of the actor as it is now (None after every actor update)
        self.published: Params = {}  # what this agent sent in its last round, per tensor
        self.aggregator = Defence()
        self.suspicion = Suspicion(detection)
        self.rounds_as_kind = 0  # consensus rounds since its behaviour last changed (silent publishes one)
        self.start_episode()
        behaviours = ["cooperative"] * n_agents
        behaviours[agent_id] = behaviour
        self.configure(behaviours, weights)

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

    def actor_inputs(self, observation: int) -> int:
        """The size of the actor's input: the agent's observation, and with ``agent_index`` its one-hot."""
        return observation + (self.n_agents if self.agent_index else 0)

    def index(self) -> tuple[int, int] | None:
        """(its id, the number of agents) where its actor's input ends with its one-hot, else None."""
        return (self.id, self.n_agents) if self.agent_index else None

    def _seen(self, observations) -> torch.Tensor:
        """What its actor learns from: the observations (T, obs), with its one-hot appended under ``agent_index``."""
        obs = observations.numpy() if isinstance(observations, torch.Tensor) else np.asarray(observations, dtype=np.float32)
        if self.agent_index:
            obs = indexed(obs, self.id, self.n_agents)
        return torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32))

    def configure(self, behaviours: list[str], weights: np.ndarray, aggregator: Defence | None = None) -> None:
        """Set every agent's behaviour, the Metropolis weights and the aggregator in force from the
        next consensus round on. An agent turning ``strategic`` gets its private critic (a copy of
        its critic); one turning ``faulty`` with ``faulty_params`` loads them; one turning
        ``silent`` publishes once more, then never."""
        kind = behaviours[self.id]
        if kind != self.behaviour:
            if KINDS[kind].private_critic and self.private_critic is None:
                self.private_critic = copy.deepcopy(self.critic)
                self.private_opt = self._critic_optimiser(self.private_critic)
            if kind == "faulty" and self.adversary.faulty_params is not None:
                self._load_shared(self.adversary.faulty_params)
            self.rounds_as_kind = 0
        self.behaviours = list(behaviours)
        self.behaviour = kind
        self.weights = np.asarray(weights, dtype=np.float64)
        if aggregator is not None:
            self.aggregator = aggregator

    # -------------------------------------------------------------- objectives
    def objective(self, next_positions: np.ndarray, rewards: np.ndarray) -> np.ndarray:
        """The reward this agent learns from at each step: its own immediate reward, or for the
        ``adversarial`` kind, on the grid ``-3 * sum_k d(s_{t+1,k}, target_k)``, elsewhere minus
        the mean reward of the other agents. ``next_positions``: the positions after each step,
        (T, N, ...); ``rewards``: every agent's immediate rewards, (T, N)."""
        if KINDS[self.behaviour].objective == "adversarial":
            if self.adversary.grid:
                return adversarial_reward(next_positions, np.asarray(self._targets()), self.adversary.grid_size)
            return -team_reward_of(rewards, [j for j in range(self.n_agents) if j != self.id])
        return np.asarray(rewards, dtype=np.float64)[..., self.id]

    def objectives(self, next_positions: np.ndarray, rewards: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(own, public)``: the reward the agent's actor pursues (:meth:`objective`) and the one its
        published networks learn: the same, but for a kind with a private critic (strategic), whose
        published networks learn minus the cooperative agents' mean reward. Any leading shape:
        ``rewards`` (..., N)."""
        own = self.objective(next_positions, rewards)
        return own, (self._negated_team_reward(rewards) if KINDS[self.behaviour].private_critic else own)

    def _targets(self) -> list[int]:
        if self.adversary.targets is not None:
            return list(self.adversary.targets)
        return default_targets(self.id, self.n_agents, self.adversary.grid_size**2 - 1)

    def _negated_team_reward(self, rewards: np.ndarray) -> np.ndarray:
        """The strategic kind's public objective: minus the cooperative agents' mean reward (of all
        other agents when none is cooperative)."""
        team = [j for j, b in enumerate(self.behaviours) if b == "cooperative"]
        return -team_reward_of(rewards, team or [j for j in range(self.n_agents) if j != self.id])

    # ------------------------------------------------------------------ acting
    def current_policy(self) -> Policy:
        """The actor as it is now, as the numpy policy it acts with (:mod:`agent.policy`)."""
        if self._policy is None:
            self._policy = Policy(layers_of(self.actor_params(), self.index()))
        return self._policy

    def policy(self, obs: np.ndarray) -> np.ndarray:
        """The actor's softmax ``pi_i(. | s)`` for one observation (float64)."""
        return self.current_policy()(obs)

    def act(self, obs: np.ndarray, episode: int) -> int:
        """Epsilon-greedy over the actor: a uniform action with probability epsilon, else a sample of pi."""
        return self.current_policy().act(self.rng, epsilon(self.cfg, episode), obs)

    def predict_rewards(self, states: np.ndarray) -> np.ndarray:
        """The reward network's estimate ``r_hat(s)`` of the team-average reward, per state."""
        with torch.no_grad():
            return self.reward_net(torch.from_numpy(states)).squeeze(-1).numpy().astype(np.float64)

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

    # ------------------------------------------------------------ diagnostics
    def start_episode(self) -> None:
        """Forget the last episode's training diagnostics, scores and missing parameters."""
        self.losses: dict[str, list[float]] = {"reward": [], "critic": [], "actor": []}
        self.entropies: list[float] = []
        self.missing = 0
        self.suspicion.start_episode()

    def note_rollout(self, trajectory) -> None:
        """The diagnostics of the states the actor acted on in an environment rollout."""
        for obs in trajectory.seen[:-1]:  # s_0..s_{T-1}
            self.note_entropy(obs)

    def update(self, episode: int, trajectory) -> ConsensusRound:
        """The learner's update after an environment rollout (the episode schedule's, steps 1-7)."""
        t = trajectory
        return self.episode_update(episode, t.states, t.positions, t.actions, t.rewards, t.observations)

    def note_entropy(self, obs: np.ndarray) -> None:
        """Record the entropy of the policy the agent acts on in ``obs`` (no random number is drawn)."""
        self.entropies.append(self.current_policy().entropy(obs))

    def diagnostics(self) -> dict[str, float | None]:
        """The episode's mean loss of every network's updates and mean policy entropy over the
        visited states (None where there was no update: a faulty agent's critic)."""
        mean = lambda xs: float(np.mean(xs)) if xs else None  # noqa: E731
        return {"reward_loss": mean(self.losses["reward"]), "critic_loss": mean(self.losses["critic"]),
                "actor_loss": mean(self.losses["actor"]), "entropy": mean(self.entropies)}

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

    def outcome(self, next_positions: np.ndarray, rewards: np.ndarray) -> dict:
        """What this agent reports of the episode just learned from: its behaviour, the cumulative
        reward of its objective, the shared parameters it holds and the ones it last published."""
        return {
            "behaviour": self.behaviour,
            "objective": float(self.objective(next_positions, rewards).sum()),
            "params": self.shared_params(),
            "published": dict(self.published),
            "training": self.diagnostics(),
            "suspicion": self.suspicion.report(),
            "suspects": list(self.suspicion.newly),
            "missing": self.missing,
        }

    # ------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "reward_net": self.reward_net.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "reward_opt": self.reward_opt.state_dict(),
            "rng": self.rng.bit_generator.state,
            "noise_rng": self.noise_rng.bit_generator.state,
            "behaviours": list(self.behaviours),
            "update_counts": dict(self.update_counts),
            "private_critic": None if self.private_critic is None else self.private_critic.state_dict(),
            "private_opt": None if self.private_opt is None else self.private_opt.state_dict(),
            "suspicion": self.suspicion.state(),
            "rounds_as_kind": self.rounds_as_kind,
        }

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.reward_net.load_state_dict(state["reward_net"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.reward_opt.load_state_dict(state["reward_opt"])
        self.rng.bit_generator.state = state["rng"]
        self.noise_rng.bit_generator.state = state["noise_rng"]
        self.behaviours = list(state["behaviours"])
        self.behaviour = self.behaviours[self.id]
        self.update_counts = dict(state["update_counts"])
        self.suspicion.load(state.get("suspicion", {"streak": {}, "suspected": []}))  # (a checkpoint without it: none suspected)
        self.rounds_as_kind = int(state.get("rounds_as_kind", 0))
        if state["private_critic"] is None:
            self.private_critic = self.private_opt = None
        else:
            self.private_critic = copy.deepcopy(self.critic)
            self.private_critic.load_state_dict(state["private_critic"])
            self.private_opt = self._critic_optimiser(self.private_critic)
            self.private_opt.load_state_dict(state["private_opt"])
        self._policy = None

