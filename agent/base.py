"""What every learner shares (:class:`Learner`): an agent's id, seeds and random streams, its
behaviour and objectives (cooperative or an adversary kind, :mod:`agent.behaviours`), its
consensus rounds (:class:`agent.rounds.SharedNetworks`), its training diagnostics, its report of
an episode and its checkpoints. A learner (:mod:`agent.paper`, :mod:`agent.ppo`, or one from
outside, :mod:`agent.learners`) adds its networks, how it acts and how it updates.

The learner does no I/O. Its updates are generators: at every consensus round they *yield* the
parameters the agent publishes (eq. 4's theta~_i) and are *sent back* the parameters received
from its neighbours, ``{j: Params}``. Whoever drives the generator moves the messages: the
in-process runner hands them over directly, the swarm's agent process carries them over Zenoh.
Both run exactly this code, so both give the same numbers.
"""

from __future__ import annotations

import copy

import numpy as np
import torch

from consensus_swarm.agent.behaviours import KINDS, AdversarySettings, adversarial_reward, default_targets, team_reward_of
from consensus_swarm.agent.consensus import Params
from consensus_swarm.agent.detection import Detection, Suspicion
from consensus_swarm.agent.optim import Adam
from consensus_swarm.agent.policy import Policy, layers_of
from consensus_swarm.agent.rounds import ConsensusRound, SharedNetworks
from consensus_swarm.agent.sharing import DEFAULT, indexed, networks
from consensus_swarm.environment.world import Spaces
from consensus_swarm.protocol.defence import Defence

AGENT_STREAM = 1  # SeedSequence stream of agents; the environment uses 0


class Learner(SharedNetworks):
    """Agent ``agent_id``'s actor, critic and reward network, its optimisers and random state, as
    every learner has them; a learner gives :meth:`_make_networks`, :meth:`_critic_optimiser`,
    :meth:`update` (and :meth:`note_rollout`, :meth:`exploration` where it needs them).

    A ``strategic`` agent also has a private critic (created, as a copy of its critic, when it
    turns strategic): its actor learns from that one, while the critic it publishes is trained
    on the negated team reward."""

    activation = "relu"  # of its networks' hidden layers (the projection aggregator evaluates them)

    def __init__(
        self,
        agent_id: int,
        n_agents: int,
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
        self.adversary = adversary
        seq = np.random.SeedSequence([seed, AGENT_STREAM, agent_id])
        init_seq, act_seq, noise_seq = seq.spawn(3)  # (its networks' initial weights, its actions, byzantine noise)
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

    # ---------------------------------------------------- what a learner gives
    def _make_networks(self, spaces: Spaces, gen: torch.Generator) -> None:
        """Its ``actor``, ``critic`` and ``reward_net`` and their optimisers (``actor_opt``,
        ``critic_opt``, ``reward_opt``), drawing initial weights from ``gen``."""
        raise NotImplementedError

    def _critic_optimiser(self, critic: torch.nn.Module) -> Adam:
        """The optimiser of ``critic`` (its own, or a strategic agent's private copy of it)."""
        raise NotImplementedError

    def update(self, episode: int, trajectory) -> ConsensusRound:
        """Its update after the environment played ``episode`` (a :class:`environment.rollout.Trajectory`,
        or a :class:`environment.batch.BatchTrajectory` for a learner of rounds), with its consensus rounds."""
        raise NotImplementedError

    def note_rollout(self, trajectory) -> None:
        """The diagnostics of the states its actor acted on (none by default)."""

    def exploration(self, episode: int) -> float:
        """The epsilon of its epsilon-greedy actions in ``episode`` (what an ``Actor`` message carries); 0: none."""
        return 0.0

    def learns_every_step(self) -> bool:
        """Whether it learns at every step of a lockstep rollout (``step_update``), else after the episode (``update``)."""
        return False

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
        """The actor as it is now, as the numpy policy it acts with (:mod:`agent.policy`: softmax over
        the actions of a :func:`agent.networks.mlp` actor)."""
        if self._policy is None:
            self._policy = Policy(layers_of(self.actor_params(), self.index()))
        return self._policy

    def policy(self, obs: np.ndarray) -> np.ndarray:
        """The actor's softmax ``pi_i(. | s)`` for one observation (float64)."""
        return self.current_policy()(obs)

    def act(self, obs: np.ndarray, episode: int) -> int:
        """Epsilon-greedy over the actor (a lockstep rollout's action): a uniform action with
        probability :meth:`exploration`, else a sample of pi."""
        return self.current_policy().act(self.rng, self.exploration(episode), obs)

    def note_entropy(self, obs: np.ndarray) -> None:
        """Record the entropy of the policy the agent acts on in ``obs`` (no random number is drawn)."""
        self.entropies.append(self.current_policy().entropy(obs))

    def predict_rewards(self, states: np.ndarray) -> np.ndarray:
        """The reward network's estimate ``r_hat(s)`` of the team-average reward, per state."""
        with torch.no_grad():
            return self.reward_net(torch.from_numpy(states)).squeeze(-1).numpy().astype(np.float64)


    # ------------------------------------------------------------ diagnostics
    def start_episode(self) -> None:
        """Forget the last episode's training diagnostics, scores and missing parameters."""
        self.losses: dict[str, list[float]] = {"reward": [], "critic": [], "actor": []}
        self.entropies: list[float] = []
        self.missing = 0
        self.suspicion.start_episode()

    def diagnostics(self) -> dict[str, float | None]:
        """The episode's mean loss of every network's updates and mean policy entropy over the
        visited states (None where there was no update: a faulty agent's critic)."""
        mean = lambda xs: float(np.mean(xs)) if xs else None  # noqa: E731
        return {"reward_loss": mean(self.losses["reward"]), "critic_loss": mean(self.losses["critic"]),
                "actor_loss": mean(self.losses["actor"]), "entropy": mean(self.entropies)}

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

