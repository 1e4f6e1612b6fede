"""One agent's actor-critic learner with consensus (the paper's section III, REFERENCE.md).

The learner does no I/O. Its updates are generators: at every consensus round they *yield* the
parameters the agent publishes (eq. 4's theta~_i) and are *sent back* the parameters received
from its neighbours, ``{j: Params}``. Whoever drives the generator moves the messages: the
in-process runner hands them over directly, the swarm's agent process carries them over Zenoh.
Both run exactly this code, so both give the same numbers.

Round structure per update (the same for every agent, so all agents stay in step):

* ``episode`` schedule: two rounds per episode, first the reward network, then the critic.
* ``step`` schedule: one round per environment step, reward network and critic together.
"""

from __future__ import annotations

from collections.abc import Generator

import numpy as np
import torch
import torch.nn.functional as F

from protocol.config import Behaviour, LearningConfig
from agent.consensus import Params, consensus_average, consensus_row
from agent.networks import forward_numpy, get_params, mlp, set_params
from agent.optim import Adam
from environment.grid import N_ACTIONS

ConsensusRound = Generator[Params, dict[int, Params], None]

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


class Learner:
    """Agent ``agent_id``'s actor, critic and reward network, its optimisers and random state."""

    def __init__(
        self,
        agent_id: int,
        n_agents: int,
        cfg: LearningConfig,
        *,
        seed: int,
        weights: np.ndarray,
        behaviour: Behaviour = "cooperative",
    ) -> None:
        self.id = agent_id
        self.n_agents = n_agents
        self.cfg = cfg
        seq = np.random.SeedSequence([seed, AGENT_STREAM, agent_id])
        init_seq, act_seq = seq.spawn(2)
        gen = torch.Generator().manual_seed(int(init_seq.generate_state(1, np.uint64)[0] >> 1))
        self.actor = mlp(n_agents, cfg.hidden, N_ACTIONS, gen)
        self.critic = mlp(n_agents, cfg.hidden, 1, gen)
        self.reward_net = mlp(n_agents, cfg.hidden, 1, gen)
        self.actor_opt = Adam(self.actor.parameters(), lr=cfg.actor_lr)
        self.critic_opt = Adam(self.critic.parameters(), lr=cfg.critic_lr)
        self.reward_opt = Adam(self.reward_net.parameters(), lr=cfg.reward_lr)
        self.rng = np.random.default_rng(act_seq)
        self.weights = np.asarray(weights, dtype=np.float64)
        self.behaviour: Behaviour = behaviour
        self.update_counts = {"reward": 0, "critic": 0, "actor": 0}
        self._policy: list[tuple[np.ndarray, np.ndarray]] | None = None

    def configure(self, behaviour: Behaviour, weights: np.ndarray) -> None:
        """Set the behaviour and the Metropolis weights in force from the next consensus round on."""
        self.behaviour = behaviour
        self.weights = np.asarray(weights, dtype=np.float64)

    # ------------------------------------------------------------------ acting
    def policy(self, obs: np.ndarray) -> np.ndarray:
        """The actor's softmax ``pi_i(. | s)`` for one observation (float64)."""
        if self._policy is None:
            layers = [self.actor[k] for k in (0, 2, 4)]
            self._policy = [
                (l.weight.detach().numpy().astype(np.float64), l.bias.detach().numpy().astype(np.float64))
                for l in layers
            ]
        logits = forward_numpy(self._policy, obs)
        z = np.exp(logits - logits.max())
        return z / z.sum()

    def act(self, obs: np.ndarray, episode: int) -> int:
        """Epsilon-greedy over the actor: a uniform action with probability epsilon, else a sample of pi."""
        if self.rng.random() < epsilon(self.cfg, episode):
            return int(self.rng.integers(N_ACTIONS))
        cdf = np.cumsum(self.policy(obs))
        return int(min(np.searchsorted(cdf, self.rng.random() * cdf[-1], side="right"), N_ACTIONS - 1))

    def predict_rewards(self, states: np.ndarray) -> np.ndarray:
        """The reward network's estimate ``r_hat(s)`` of the team-average reward, per state."""
        with torch.no_grad():
            return self.reward_net(torch.from_numpy(states)).squeeze(-1).numpy().astype(np.float64)

    # --------------------------------------------------------------- consensus
    def _consensus(self, nets: dict[str, torch.nn.Module]) -> ConsensusRound:
        """One round of eq. (4) over the given networks; a malicious agent keeps its own."""
        own: Params = {f"{prefix}/{k}": v for prefix, net in nets.items() for k, v in get_params(net).items()}
        received = yield own
        if self.behaviour == "malicious":
            return
        row = consensus_row(self.weights, self.id, self.behaviour)
        averaged = consensus_average(row, {**received, self.id: own})
        for prefix, net in nets.items():
            set_params(net, {k.split("/", 1)[1]: v for k, v in averaged.items() if k.startswith(prefix + "/")})

    # -------------------------------------------------------- episode schedule
    def _fit(self, opt: Adam, loss_fn, steps: int, counter: str) -> float:
        loss = torch.zeros(())
        for _ in range(steps):
            opt.zero_grad()
            loss = loss_fn()
            loss.backward()
            opt.step()
            self.update_counts[counter] += 1
        return float(loss.detach())

    def episode_update(
        self, episode: int, states: np.ndarray, actions: np.ndarray, rewards: np.ndarray
    ) -> ConsensusRound:
        """The reference code's per-episode update (REFERENCE.md, schedule "episode", steps 1-7).

        ``states``: observations s_0..s_T, shape (T+1, N); ``actions``: a_0..a_{T-1};
        ``rewards``: this agent's own r_1..r_T. Sets ``self.predicted_rewards`` to r_hat(s_t).
        """
        cfg = self.cfg
        T = len(actions)
        s = torch.from_numpy(np.ascontiguousarray(states[:T], dtype=np.float32))
        s_final = torch.from_numpy(np.ascontiguousarray(states[T:], dtype=np.float32))
        r = torch.from_numpy(np.asarray(rewards, dtype=np.float32)).unsqueeze(-1)
        a = torch.from_numpy(np.asarray(actions, dtype=np.int64))

        # 1. Reward network: MSE of r_hat(s_t) against r_{t+1} (eq. 5 as full-batch Adam steps).
        self._fit(self.reward_opt, lambda: F.mse_loss(self.reward_net(s), r), cfg.reward_steps, "reward")
        # 2. Consensus on lambda (eq. 4).
        yield from self._consensus({"reward": self.reward_net})
        # 3. Returns of the estimated team reward, standardised; a malicious agent uses its own.
        self.predicted_rewards = self.predict_rewards(s.numpy())
        basis = rewards if self.behaviour == "malicious" else self.predicted_rewards
        g = standardise(discounted_returns(np.asarray(basis, dtype=np.float64), cfg.gamma))
        # 4. Targets y_t = G_t + gamma^(T-t) V(s_T) and advantages delta_t = y_t - V(s_t).
        with torch.no_grad():
            v_final = float(self.critic(s_final).squeeze())
            discount = cfg.gamma ** (T - np.arange(T, dtype=np.float64))
            y = torch.from_numpy((g + discount * v_final).astype(np.float32)).unsqueeze(-1)
            delta = (y - self.critic(s)).squeeze(-1)
        # 5. Critic: max(100 - e, 1) steps of MSE to y (eq. 6 as full-batch Adam steps).
        self._fit(self.critic_opt, lambda: F.mse_loss(self.critic(s), y), critic_steps(cfg, episode), "critic")
        # 6. Actor: max(10 - e // 10, 1) steps of delta-weighted cross-entropy on the actions taken.
        def actor_loss() -> torch.Tensor:
            logp = F.log_softmax(self.actor(s), dim=-1).gather(1, a.unsqueeze(-1)).squeeze(-1)
            return -(delta * logp).mean()

        self._fit(self.actor_opt, actor_loss, actor_steps(cfg, episode), "actor")
        self._policy = None
        # 7. Consensus on v (eq. 4). The actor is never shared.
        yield from self._consensus({"critic": self.critic})

    # ----------------------------------------------------------- step schedule
    def step_update(
        self, obs: np.ndarray, action: int, reward: float, next_obs: np.ndarray, terminal: bool
    ) -> ConsensusRound:
        """One step of the paper's eqs. (1)-(6) (Zhang et al.'s online algorithm), then eq. (4).

        Sets ``self.predicted_reward`` to r_hat(s_t), the estimate the actor's TD error used.
        """
        gamma = self.cfg.gamma
        s = torch.from_numpy(np.asarray(obs, dtype=np.float32)).unsqueeze(0)
        s_next = torch.from_numpy(np.asarray(next_obs, dtype=np.float32)).unsqueeze(0)
        with torch.no_grad():
            v_s = float(self.critic(s).squeeze())
            v_next = float(self.critic(s_next).squeeze())
            r_hat = float(self.reward_net(s).squeeze())
        self.predicted_reward = r_hat
        # Eq. (1) with the agent's own reward; the actor's TD error uses the team estimate r_hat,
        # except for a malicious agent, which follows its own reward.
        delta = td_error(reward, v_s, v_next, gamma, terminal)
        actor_delta = delta if self.behaviour == "malicious" else td_error(r_hat, v_s, v_next, gamma, terminal)
        target = torch.tensor([[v_s + delta]], dtype=torch.float32)
        r = torch.tensor([[reward]], dtype=torch.float32)
        a = torch.tensor([action], dtype=torch.int64)
        # Eq. (6): v~ = v + alpha delta grad V(s_t)  (one Adam step on the squared TD error).
        self._fit(self.critic_opt, lambda: F.mse_loss(self.critic(s), target), 1, "critic")
        # Eq. (5): lambda~ = lambda + alpha (r - r_hat) grad r_hat  (one Adam step).
        self._fit(self.reward_opt, lambda: F.mse_loss(self.reward_net(s), r), 1, "reward")
        # Policy gradient step: theta <- theta + alpha_theta delta~ grad log pi(a_t | s_t).
        self._fit(
            self.actor_opt,
            lambda: -actor_delta * F.log_softmax(self.actor(s), dim=-1).gather(1, a.unsqueeze(-1)).sum(),
            1,
            "actor",
        )
        self._policy = None
        # Eq. (4) on lambda~ and v~ together.
        yield from self._consensus({"reward": self.reward_net, "critic": self.critic})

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
            "behaviour": self.behaviour,
            "update_counts": dict(self.update_counts),
        }

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.reward_net.load_state_dict(state["reward_net"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.reward_opt.load_state_dict(state["reward_opt"])
        self.rng.bit_generator.state = state["rng"]
        self.behaviour = state["behaviour"]
        self.update_counts = dict(state["update_counts"])
        self._policy = None


def make_learner(cfg, weights: np.ndarray, agent_id: int) -> Learner:
    """Agent ``agent_id`` of the run configured by ``cfg`` (a ``protocol.config.RunConfig``)."""
    torch.set_num_threads(1)  # same kernels, same float sums, whichever process runs the agent
    return Learner(
        agent_id, cfg.agents, cfg.learning, seed=cfg.seed, weights=weights, behaviour=cfg.behaviours()[agent_id]
    )
