"""How an agent combines its parameters with its neighbours' in a consensus round: the aggregators.

Every aggregator is a pure function of the agent's own parameters, the parameters it received
(``{j: Params}``, any subset of its neighbours: a silent or late neighbour is simply absent) and
its row of the Metropolis weights (eq. 7); it returns the agent's new parameters. Sums run over
agents in increasing id, in float64, then round to float32, so the result never depends on the
order in which messages arrived, and both transports give the same bits.

* ``metropolis``: eq. (4), ``theta_i <- sum_j w(i,j) theta_j``; a missing neighbour's weight goes
  to the agent's own (so the row still sums to 1).
* ``none``: no consensus at all, ``theta_i <- theta_i``: every agent learns alone from its own
  reward (the baseline that says whether consensus helps); it still publishes and scores its
  neighbours, so everything else of a round is the same.
* ``trimmed-mean`` (W-MSR, LeBlanc et al., "Resilient asymptotic consensus in robust networks",
  IEEE JSAC 2013): per coordinate, drop the ``trim`` largest neighbour values above the agent's
  own and the ``trim`` smallest below it (all of them where there are fewer), then apply the
  Metropolis weights to the rest; dropped weights go to the agent's own.
* ``median``: the coordinate-wise median of the agent's own and its neighbours' values.
* ``clipped`` (centered clipping, Karimireddy, He, Jaggi, "Learning from history for Byzantine
  robust optimization", ICML 2021): ``theta_i + sum_j w(i,j) clip(theta_j - theta_i, tau)`` per
  network, where ``clip(v, tau) = v min(1, tau / |v|)``: a neighbour moves the agent by at most
  ``tau`` (times its weight).
* ``projection`` (RPBCAC, Figura, Lin, Liu, Gupta, "Resilient consensus-based multi-agent
  reinforcement learning with function approximation", 2021; code mfigura/Resilient-consensus-
  based-MARL, ``RPBCAC_agent``): the hidden layers take the resilient aggregate of own and
  neighbours' values (per coordinate, every value clipped into [min(H-th smallest, own),
  max(H-th largest, own)], then the plain mean); the output layer is projected: every neighbour's
  output layer is evaluated on the agent's own states through the new hidden layers, the
  estimates are aggregated the same way per state, and the agent's output layer takes one
  normalised least-squares step towards them, ``w <- w - mean_n e_n phi_n / (|phi_n|^2 + 1)``
  (RPBCAC's ``critic_update_team``: an SGD step on a loss weighted ``1 / (2 lr (|phi|^2 + 1))``);
  a shared actor's output layer (one output per action, on the agent's own actor inputs) output
  by output, the same way (ours: RPBCAC shares no actor).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from consensus_swarm.agent.consensus import Params, consensus_average
from consensus_swarm.protocol.defence import AGGREGATORS, TRIMMING, Defence  # noqa: F401 - (AGGREGATORS, TRIMMING: importable beside the aggregators they name)

Aggregator = Defence  # the defence under the name of what it chooses: the aggregator and its parameters


def _stack(own: Params, received: Mapping[int, Params], name: str) -> tuple[np.ndarray, np.ndarray]:
    """Own value (d,) and the neighbours' values (k, d) of one tensor, neighbours in increasing id."""
    mine = own[name].astype(np.float64).ravel()
    theirs = np.array([received[j][name].astype(np.float64).ravel() for j in sorted(received)]).reshape(len(received), -1)
    return mine, theirs


def _weights(row: np.ndarray, agent: int, received: Mapping[int, Params]) -> tuple[float, np.ndarray]:
    """The agent's own weight (its row's own entry plus those of absent neighbours) and the
    weights of the neighbours it received from, in increasing id."""
    present = sorted(received)
    others = [j for j in range(len(row)) if j != agent and row[j] != 0.0 and j not in received]
    return float(row[agent] + sum(row[j] for j in others)), np.array([row[j] for j in present], dtype=np.float64)


def _shaped(own: Params, flat: dict[str, np.ndarray]) -> Params:
    return {name: flat[name].reshape(own[name].shape).astype(np.float32) for name in own}


def metropolis(row: np.ndarray, agent: int, own: Params, received: Mapping[int, Params]) -> Params:
    """Eq. (4) (:func:`agent.consensus.consensus_average`) with the weights of absent neighbours
    folded into the agent's own."""
    w_own, _ = _weights(row, agent, received)
    folded = np.array([w_own if j == agent else (row[j] if j in received else 0.0) for j in range(len(row))])
    return consensus_average(folded, {**received, agent: own})


def trimmed_mean(row: np.ndarray, agent: int, own: Params, received: Mapping[int, Params], trim: int) -> Params:
    """W-MSR: per coordinate, drop up to ``trim`` neighbour values above the agent's own (the
    largest) and up to ``trim`` below it (the smallest), then eq. (4) over the rest."""
    w_own, w = _weights(row, agent, received)
    out = {}
    for name in own:
        mine, theirs = _stack(own, received, name)
        if len(w) == 0:
            out[name] = mine
            continue
        # rank 0 = largest (descending) / smallest (ascending); ties in increasing agent id
        down = np.argsort(np.argsort(-theirs, axis=0, kind="stable"), axis=0, kind="stable")
        up = np.argsort(np.argsort(theirs, axis=0, kind="stable"), axis=0, kind="stable")
        dropped = ((theirs > mine) & (down < trim)) | ((theirs < mine) & (up < trim))
        kept_w = np.where(dropped, 0.0, w[:, None])
        acc = (w_own + np.where(dropped, w[:, None], 0.0).sum(axis=0)) * mine
        for k in range(len(w)):
            acc = acc + kept_w[k] * theirs[k]
        out[name] = acc
    return _shaped(own, out)


def median(own: Params, received: Mapping[int, Params]) -> Params:
    """The coordinate-wise median of the agent's own and its neighbours' values."""
    out = {}
    for name in own:
        mine, theirs = _stack(own, received, name)
        out[name] = np.median(np.vstack([mine[None], theirs]), axis=0)
    return _shaped(own, out)


def _networks(params: Params) -> dict[str, list[str]]:
    """Tensor names by network prefix (``critic``, ``reward``), in order."""
    nets: dict[str, list[str]] = {}
    for name in params:
        nets.setdefault(name.split("/", 1)[0], []).append(name)
    return nets


def clipped(row: np.ndarray, agent: int, own: Params, received: Mapping[int, Params], clip: float) -> Params:
    """Centered clipping around the agent's own parameters, one network (all its tensors) at a time."""
    _, w = _weights(row, agent, received)
    out = {}
    for names in _networks(own).values():
        mine = np.concatenate([own[n].astype(np.float64).ravel() for n in names])
        acc = mine.copy()
        for k, j in enumerate(sorted(received)):
            diff = np.concatenate([received[j][n].astype(np.float64).ravel() for n in names]) - mine
            norm = float(np.linalg.norm(diff))
            acc = acc + w[k] * (diff if norm <= clip else diff * (clip / norm))
        start = 0
        for n in names:
            size = own[n].size
            out[n] = acc[start:start + size]
            start += size
    return _shaped(own, out)


def resilient_mean(own_values: np.ndarray, values: np.ndarray, trim: int) -> np.ndarray:
    """RPBCAC's ``_resilient_aggregation``: over the agent's own and its neighbours' values
    (``own_values`` (d,), ``values`` (k, d)), clip every value into [min(H-th smallest, own),
    max(H-th largest, own)] (all values sorted, own included) and average."""
    stacked = np.vstack([own_values[None], values])
    ordered = np.sort(stacked, axis=0)
    n = len(stacked)
    lower = np.minimum(ordered[min(trim, n - 1)], own_values)
    upper = np.maximum(ordered[max(n - trim - 1, 0)], own_values)
    return np.clip(stacked, lower, upper).mean(axis=0)


ACTIVATIONS = {"relu": lambda h: np.maximum(h, 0.0), "tanh": np.tanh}  # the paper learner's networks, the ppo learner's


def _features(params: Params, net: str, states: np.ndarray, activation: str = "relu") -> np.ndarray:
    """The net's last hidden layer (f(f(s W0' + b0) W2' + b2), f its activation) on ``states`` (float64)."""
    h = states.astype(np.float64)
    f = ACTIVATIONS[activation]
    for layer in ("0", "2"):
        h = f(h @ params[f"{net}/{layer}.weight"].astype(np.float64).T + params[f"{net}/{layer}.bias"])
    return h


def projection(own: Params, received: Mapping[int, Params], trim: int, states: np.ndarray,
               activation: str = "relu") -> Params:
    """RPBCAC: resilient mean of the hidden layers, projection of the output layer on ``states``."""
    flat = {}
    for name in own:
        mine, theirs = _stack(own, received, name)
        flat[name] = resilient_mean(mine, theirs, trim)
    out = _shaped(own, flat)
    for net in _networks(own):
        w_name, b_name = f"{net}/4.weight", f"{net}/4.bias"
        phi = _features(out, net, states, activation)  # (n, h) through the aggregated hidden layers
        rows_w, rows_b = [], []
        for k in range(own[w_name].shape[0]):  # each output of the net (one for a critic, an actor's every action)
            estimate = lambda p: phi @ p[w_name][k].astype(np.float64) + float(p[b_name].astype(np.float64)[k])  # noqa: E731
            mine = estimate(own)
            theirs = np.array([estimate(received[j]) for j in sorted(received)]).reshape(len(received), -1)
            target = resilient_mean(mine, theirs, trim)
            w = own[w_name][k].astype(np.float64)
            b = float(own[b_name].astype(np.float64)[k])
            error = phi @ w + b - target
            scale = 1.0 / ((phi**2).sum(axis=1) + 1.0)
            rows_w.append(w - (error * scale) @ phi / len(phi))
            rows_b.append(b - float((error * scale).mean()))
        out[w_name] = np.array(rows_w).reshape(own[w_name].shape).astype(np.float32)
        out[b_name] = np.array(rows_b).reshape(own[b_name].shape).astype(np.float32)
    return out


def aggregate(aggregator: Defence, row: np.ndarray, agent: int, own: Params, received: Mapping[int, Params],
              states: np.ndarray | None = None, activation: str = "relu") -> Params:
    """The agent's new parameters under ``aggregator`` (``states``: the agent's states, and
    ``activation``: its networks' hidden activation, for projection); the :class:`Defence` is
    valid by construction (:mod:`protocol.defence` checks it)."""
    name = aggregator.aggregator
    if name == "metropolis":
        return metropolis(row, agent, own, received)
    if name == "none":
        return {k: v.astype(np.float32, copy=True) for k, v in own.items()}
    if name == "trimmed-mean":
        return trimmed_mean(row, agent, own, received, aggregator.trim)
    if name == "median":
        return median(own, received)
    if name == "clipped":
        return clipped(row, agent, own, received, aggregator.clip)
    assert name == "projection", name
    if states is None:
        raise ValueError("the projection aggregator needs the agent's states")
    return projection(own, received, aggregator.trim, np.atleast_2d(states), activation)
