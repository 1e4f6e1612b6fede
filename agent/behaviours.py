"""What an agent does with its networks: cooperate, or one of the adversary kinds.

Every behaviour is one :class:`Kind`, defined here once; the config, the CLI, the messages and the
learner all take their names from :data:`KINDS`. A kind fixes four things:

* ``objective``: the reward the agent learns from (``team-estimate``: its reward network's
  estimate of the team-average reward, eq. 4's consensus of lambda; ``own``: its own immediate
  reward; ``adversarial``: the reference code's adversarial reward; ``strategic``: its own reward
  privately, the negated team reward publicly);
* ``averages``: whether it applies the consensus step (4) to its own networks;
* ``trains_shared``: whether it trains the critic and reward network it publishes;
* ``publishes``: ``held`` (the networks it holds), ``corrupted`` (altered, see byzantine) or
  ``nothing`` (after its first round as that kind: silent).

Under a shared actor (``share`` with ``actor``: not in the paper, :mod:`agent.sharing`) the actor
is one more network a kind publishes and averages, by the same three fields: it averages the actor
where it averages the critic, publishes it as it publishes the critic (held, corrupted, nothing),
and a kind that does not train what it shares (faulty) does not train its actor either. Each
kind's ``actor`` says what that makes of it; the strategic kind has no public actor of its own
(its published actor is the one it acts with).

Pure data and numpy: no torch, so the configuration can import it cheaply.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

import numpy as np

Objective = Literal["team-estimate", "own", "adversarial", "strategic"]

ADVERSARY_SCALE = 3.0  # the reference code's factor: r_adv = -3 * sum_k d(s_k, target_k)


@dataclass(frozen=True)
class Kind:
    name: str
    objective: Objective
    averages: bool
    trains_shared: bool
    publishes: Literal["held", "corrupted", "nothing"]
    summary: str
    source: str
    actor: str = ""  # what it publishes as its actor, and whether it averages it, when the actor is shared (ours)

    @property
    def private_critic(self) -> bool:
        """Its actor learns from a critic of its own, not the one it publishes (whose objective is
        another: the strategic kind's negated team reward)."""
        return self.objective == "strategic"


KINDS: dict[str, Kind] = {k.name: k for k in (
    Kind("cooperative", "team-estimate", True, True, "held",
         "learns from the consensus estimate of the team-average reward; averages with Metropolis weights",
         "the paper, section III-A; Zhang et al. 2018",
         "publishes the actor it holds and averages it by the aggregator in force (Zhang and Zavlanos 2019's policy "
         "consensus)"),
    Kind("greedy", "own", False, True, "held",
         "skips eq. (4), optimises its own reward, publishes its networks",
         "the paper, section III-B, read literally; RPBCAC's greedy agent (Figura et al.)",
         "publishes its own actor, trained on its own reward; does not average it"),
    Kind("adversarial", "adversarial", False, True, "held",
         "learns from -3 * sum_k d(s_k, target_k), targets pulling the others off the consensus cell; "
         "skips eq. (4) unless adversary_consensus is join",
         "the reference code of [15], asokraju/Adv-MARL learner.py at 7d9cfbf (adv_des, -3 * Manhattan)",
         "publishes its actor, trained on the adversarial reward (a policy that leads the others off their goal); "
         "averages it only with adversary_consensus join"),
    Kind("strategic", "strategic", False, True, "held",
         "optimises its own reward with a private critic; publishes a critic and reward network trained "
         "on the negated team reward of the cooperative agents",
         "RPBCAC's malicious agent (mfigura/Resilient-consensus-based-MARL, Malicious_CAC_agent)",
         "publishes the actor it acts with, trained on its own reward from its private critic; does not average it "
         "(its attack stays the published critic and reward network)"),
    Kind("faulty", "own", False, False, "held",
         "its critic and reward network stay fixed (stuck-at fault); trains only its actor, on its own reward",
         "RPBCAC's faulty agent (Faulty_CAC_agent)",
         "its actor is stuck too: it acts with and publishes the actor it held when it turned faulty (its initial one "
         "from the start), never trained again; does not average it"),
    Kind("byzantine", "own", False, True, "corrupted",
         "learns as greedy, publishes its parameters scaled by byzantine_scale, or Gaussian noise of std "
         "byzantine_noise (finite values that pass every message check)",
         "Byzantine insiders of the resilient-consensus literature (LeBlanc et al. 2013)",
         "publishes its actor scaled by byzantine_scale (its log standard deviation too), or Gaussian noise; acts "
         "with its own, trained as greedy's; does not average it"),
    Kind("silent", "own", False, True, "nothing",
         "learns as greedy and never publishes after its first round as silent: its neighbours' rounds go on "
         "without it only with round_timeout",
         "a crash (omission) fault: a process that stops sending (Lynch, Distributed Algorithms, 1996)",
         "publishes what its first round as silent carries (on the step schedule its actor too; on the episode schedule "
         "the reward network alone), then nothing; trains its actor as greedy; does not average it"),
)}

BEHAVIOURS: tuple[str, ...] = tuple(KINDS)
ADVERSARIES: tuple[str, ...] = tuple(k for k in KINDS if k != "cooperative")
DEFAULT_ADVERSARY = "greedy"
ALIASES = {"malicious": DEFAULT_ADVERSARY}  # ``ID:malicious``: an adversary of the default kind


def canonical(name: str) -> str:
    """The kind called ``name`` (``malicious`` is another name of ``greedy``, the default adversary); ValueError if none."""
    name = ALIASES.get(name, name)
    if name not in KINDS:
        raise ValueError(f"unknown behaviour {name!r}; choose one of {', '.join(BEHAVIOURS)}")
    return name


AGENT_NAME = re.compile(r"[A-Za-z_][\w.-]*")  # an agent's name in its world (PettingZoo's, VMAS's: speaker_0)


def parse_agent(value: int | str) -> int | str:
    """An agent as its 0-based id (an int, or digits) or its world's name (a scheduled change's
    ``agent`` and ``isolate``), turned into its id once the world is known (:meth:`config.RunConfig.with_agent_ids`)."""
    if isinstance(value, str) and value.isdigit():
        value = int(value)
    if isinstance(value, int) and not isinstance(value, bool) and value >= 0:
        return value
    if isinstance(value, str) and AGENT_NAME.fullmatch(value):
        return value
    raise ValueError(f"{value!r} is not an agent; give its 0-based id or its world's name (e.g. 0 or listener_0)")


def parse_malicious(item: int | str) -> tuple[int | str, str]:
    """``ID``, ``NAME``, ``ID:KIND`` or ``NAME:KIND`` (``--malicious`` and the config's ``malicious``)
    as (id or name, kind); a name is the world's name of an agent, turned into its id once the
    world is known (:meth:`config.RunConfig.with_agent_ids`)."""
    if isinstance(item, bool):
        raise ValueError(f"{item!r} is not an agent id; write ID or ID:KIND, e.g. 0 or 0:adversarial")
    if isinstance(item, int):
        return item, DEFAULT_ADVERSARY
    head, _, kind = str(item).partition(":")
    try:
        agent: int | str = int(head)
    except ValueError:
        if not AGENT_NAME.fullmatch(head):
            raise ValueError(
                f"{item!r} is not ID, NAME, ID:KIND or NAME:KIND, e.g. 0, 0:adversarial or speaker_0:byzantine"
            ) from None
        agent = head
    kind = canonical(kind) if kind else DEFAULT_ADVERSARY
    if kind == "cooperative":
        raise ValueError(f"{item!r}: cooperative is not an adversary kind; choose one of {', '.join(ADVERSARIES)}")
    return agent, kind


def applies_consensus(kind: str, adversary_consensus: str) -> bool:
    """Whether an agent of ``kind`` averages its networks with its neighbours' (eq. 4).

    Every adversary skips it (its weight row is e_i, section III-B), except an ``adversarial``
    agent with ``adversary_consensus: join``, which averages as the reference code's did."""
    return KINDS[kind].averages or (kind == "adversarial" and adversary_consensus == "join")


def default_targets(agent: int, n_agents: int, consensus_cell: int) -> list[int]:
    """The adversarial agent's targets: itself to the consensus cell, every other agent to cell 0."""
    targets = [0] * n_agents
    targets[agent] = consensus_cell
    return targets


def adversarial_reward(positions: np.ndarray, targets: np.ndarray, grid_size: int) -> np.ndarray:
    """``-3 * sum_k |row_k - row(target_k)| + |col_k - col(target_k)|`` per time step.

    ``positions``: (T, N) or (N,) cell indices; ``targets``: (N,) cells. The reference code's
    adversary reward (Manhattan distance of every agent to its adversarial target)."""
    positions = np.asarray(positions, dtype=np.int64)
    targets = np.asarray(targets, dtype=np.int64)
    rows, cols = np.divmod(positions, grid_size)
    trows, tcols = np.divmod(targets, grid_size)
    return -ADVERSARY_SCALE * (np.abs(rows - trows) + np.abs(cols - tcols)).sum(axis=-1).astype(np.float64)


def team_reward_of(rewards: np.ndarray, cooperative: list[int]) -> np.ndarray:
    """Per time step, the mean immediate reward of the ``cooperative`` agents (``rewards``: (T, N) or (N,))."""
    rewards = np.asarray(rewards, dtype=np.float64)
    return rewards[..., cooperative].mean(axis=-1)


def shared_shapes(inputs: int, hidden: int) -> dict[str, tuple[int, ...]]:
    """Names and shapes of the tensors an agent of the paper learner publishes: its reward network
    and critic, each the world's state (``inputs`` values; the grid's: one per agent) ->
    Dense(hidden) -> Dense(hidden) -> Dense(1) (``agent.networks.mlp``). Another learner's are its
    description's (``agent.learners.LearnerKind.published``)."""
    layer = {"0.weight": (hidden, inputs), "0.bias": (hidden,), "2.weight": (hidden, hidden), "2.bias": (hidden,),
             "4.weight": (1, hidden), "4.bias": (1,)}
    return {f"{net}/{name}": shape for net in ("reward", "critic") for name, shape in layer.items()}


def check_faulty_params(path: str, want: dict[str, tuple[int, ...]]) -> None:
    """Refuse a ``faulty_params`` file that does not hold finite tensors of the published names and
    shapes ``want`` (its learner's, :meth:`agent.learners.LearnerKind.published`)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            got = {k: data[k] for k in data.files}
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a .npz of arrays ({exc})") from None
    missing, extra = sorted(set(want) - set(got)), sorted(set(got) - set(want))
    if missing or extra:
        raise ValueError(f"{path}: needs exactly the tensors {', '.join(want)} (missing {missing}, unexpected {extra})")
    for name, shape in want.items():
        a = got[name]
        if a.shape != shape or a.dtype.kind != "f" or not np.isfinite(a).all():
            raise ValueError(f"{path}: {name} must be finite floats of shape {list(shape)}, got {a.dtype}{list(a.shape)}")


@dataclass(frozen=True)
class AdversarySettings:
    """The adversary kinds' parameters (the run configuration's ``adversary_*``, ``byzantine_*``,
    ``faulty_params``) and the world they play in (the ``adversarial`` kind's targets are the grid's)."""

    grid: bool = True  # on the grid the adversarial kind pulls the others to its targets; elsewhere it learns minus their reward
    grid_size: int = 6
    targets: tuple[int, ...] | None = None  # adversarial: per agent, the cell it pulls that agent to
    consensus: str = "skip"  # adversarial: skip or join eq. (4)
    byzantine_scale: float = -10.0
    byzantine_noise: float | None = None
    faulty_params: dict[str, np.ndarray] | None = None  # faulty: the tensors it publishes, None: those it holds


def adversary_settings(cfg) -> AdversarySettings:
    """The adversary kinds' parameters of the run configured by ``cfg`` (a ``RunConfig``)."""
    faulty = None
    if cfg.faulty_params is not None:
        with np.load(cfg.faulty_params, allow_pickle=False) as data:
            faulty = {k: data[k].astype(np.float32) for k in data.files}
    return AdversarySettings(
        grid=cfg.env == "grid",
        grid_size=cfg.grid_size,
        targets=None if cfg.adversary_targets is None else tuple(cfg.adversary_targets),
        consensus=cfg.adversary_consensus,
        byzantine_scale=cfg.byzantine_scale,
        byzantine_noise=cfg.byzantine_noise,
        faulty_params=faulty,
    )
