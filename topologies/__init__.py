"""Communication graphs: the YAML file format, its loader and generators of common graphs.

A topology file::

    name: ring-5            # optional, defaults to the file name
    description: ...        # optional
    agents: 5               # number of agents, ids 0..agents-1
    edges:                  # undirected, each pair once, no self loops
      - [0, 1]
      - [1, 2]

The loader rejects anything else with a :class:`TopologyError` whose one-line message names the
file and the problem.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from consensus_swarm.topologies.weights import degrees, metropolis_weights

SHIPPED = Path(__file__).resolve().parent
ALLOWED_KEYS = {"name", "description", "agents", "edges"}


class TopologyError(ValueError):
    """A topology file or graph that cannot be used; the message is one line naming the file."""


@dataclass(frozen=True)
class Topology:
    name: str
    n_agents: int
    edges: tuple[tuple[int, int], ...]
    source: str = "generated"
    description: str = field(default="", compare=False)

    @property
    def weights(self) -> np.ndarray:
        """The Metropolis weight matrix of eq. (7)."""
        return metropolis_weights(self.n_agents, self.edges)

    @property
    def degrees(self) -> np.ndarray:
        return degrees(self.n_agents, self.edges)

    def to_dict(self) -> dict:
        return {"name": self.name, "agents": self.n_agents, "edges": [list(e) for e in self.edges]}


def validate(name: str, n_agents: int, edges, where: str) -> Topology:
    """Check a graph (ids, self loops, duplicates, connectivity) and build the :class:`Topology`."""
    if isinstance(n_agents, bool) or not isinstance(n_agents, int) or n_agents < 1:
        raise TopologyError(f"{where}: 'agents' must be a positive integer, got {n_agents!r}")
    if not isinstance(edges, list):
        raise TopologyError(f"{where}: 'edges' must be a list of [i, j] pairs, got {type(edges).__name__}")
    seen: set[tuple[int, int]] = set()
    clean: list[tuple[int, int]] = []
    for k, edge in enumerate(edges):
        if (
            not isinstance(edge, (list, tuple))
            or len(edge) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) for v in edge)
        ):
            raise TopologyError(f"{where}: edge #{k} must be a pair of integer ids [i, j], got {edge!r}")
        i, j = edge
        for v in (i, j):
            if not 0 <= v < n_agents:
                raise TopologyError(f"{where}: edge #{k} {[i, j]} has id {v} outside 0..{n_agents - 1}")
        if i == j:
            raise TopologyError(f"{where}: edge #{k} {[i, j]} is a self loop; remove it")
        key = (min(i, j), max(i, j))
        if key in seen:
            raise TopologyError(f"{where}: edge #{k} {[i, j]} duplicates an earlier edge; list each pair once")
        seen.add(key)
        clean.append(key)
    reached = component(n_agents, clean)
    if len(reached) != n_agents:
        cut = sorted(set(range(n_agents)) - reached)
        raise TopologyError(
            f"{where}: graph is disconnected (agents {cut} unreachable from agent 0); consensus needs a connected graph"
        )
    return Topology(name=name, n_agents=n_agents, edges=tuple(sorted(clean)), source=where)


def component(n: int, edges: list[tuple[int, int]]) -> set[int]:
    adj: dict[int, list[int]] = {v: [] for v in range(n)}
    for i, j in edges:
        adj[i].append(j)
        adj[j].append(i)
    seen, stack = {0}, [0]
    while stack:
        for w in adj[stack.pop()]:
            if w not in seen:
                seen.add(w)
                stack.append(w)
    return seen


def describe_yaml_error(exc: yaml.YAMLError) -> str:
    """A YAML parse error in one line: ``not valid YAML at line N: problem``."""
    mark = getattr(exc, "problem_mark", None)
    at = f" at line {mark.line + 1}" if mark is not None else ""
    return f"not valid YAML{at}: {getattr(exc, 'problem', exc)}"


def resolve(spec: str | Path) -> Path:
    """A topology argument as a file: an existing path, else a shipped graph by name (``ring-5``)."""
    path = Path(spec)
    if path.exists():
        return path
    shipped = SHIPPED / f"{spec}.yaml"
    if shipped.exists():
        return shipped
    names = ", ".join(shipped_names())
    raise TopologyError(f"{spec}: no such topology file (shipped graphs: {names})")


def shipped_names() -> list[str]:
    return sorted(p.stem for p in SHIPPED.glob("*.yaml"))


def load_topology(spec: str | Path, n_agents: int | None = None) -> Topology:
    """Load and validate a topology file; with ``n_agents``, also check it matches the run."""
    path = resolve(spec)
    where = str(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise TopologyError(f"{where}: cannot read file ({exc.__class__.__name__}: {exc})") from None
    except yaml.YAMLError as exc:
        raise TopologyError(f"{where}: {describe_yaml_error(exc)}") from None
    if not isinstance(data, dict):
        raise TopologyError(f"{where}: expected a mapping with keys 'agents' and 'edges', got {type(data).__name__}")
    unknown = sorted(set(data) - ALLOWED_KEYS)
    if unknown:
        raise TopologyError(f"{where}: unknown key(s) {unknown}; allowed keys are {sorted(ALLOWED_KEYS)}")
    for key in ("agents", "edges"):
        if key not in data:
            raise TopologyError(f"{where}: missing key '{key}'")
    topo = validate(str(data.get("name") or path.stem), data["agents"], data["edges"], where)
    topo = Topology(topo.name, topo.n_agents, topo.edges, where, str(data.get("description") or ""))
    if n_agents is not None and topo.n_agents != n_agents:
        raise TopologyError(
            f"{where}: graph has {topo.n_agents} agents but the run has {n_agents}; use a graph for {n_agents} agents or set "
            f"--agents {topo.n_agents}"
        )
    return topo


# ----------------------------------------------------------------- generators
def complete(n: int) -> Topology:
    return validate(f"complete-{n}", n, [[i, j] for i in range(n) for j in range(i + 1, n)], "generated")


def ring(n: int) -> Topology:
    edges = [[i, (i + 1) % n] for i in range(n)] if n > 2 else [[0, 1]][: n - 1]
    return validate(f"ring-{n}", n, edges, "generated")


def star(n: int) -> Topology:
    return validate(f"star-{n}", n, [[0, j] for j in range(1, n)], "generated")


def line(n: int) -> Topology:
    return validate(f"line-{n}", n, [[i, i + 1] for i in range(n - 1)], "generated")


def circulant(n: int, k: int = 3) -> Topology:
    """Each agent linked to the ``k`` nearest on either side around a circle (complete once ``2k + 1 >= n``)."""
    edges = {tuple(sorted((i, (i + d) % n))) for i in range(n) for d in range(1, k + 1) if (i + d) % n != i}
    return validate(f"circulant-{n}", n, [list(e) for e in sorted(edges)], "generated")


def random_connected(n: int, p: float = 0.3, seed: int = 0) -> Topology:
    """A random spanning tree (connectivity) plus every other edge with probability ``p``."""
    rng = np.random.default_rng(seed)
    order = rng.permutation(n).tolist()
    edges = {tuple(sorted((order[k], order[int(rng.integers(k))]))) for k in range(1, n)}
    for i in range(n):
        for j in range(i + 1, n):
            if rng.random() < p:
                edges.add((i, j))
    return validate(f"random-{n}", n, [list(e) for e in sorted(edges)], "generated")


GENERATORS = {"complete": complete, "ring": ring, "star": star, "line": line, "circulant": circulant,
              "random": random_connected}


def _yaml_scalar(text: str) -> str:
    """``text`` as a YAML scalar: plain when it reads back as itself, else double-quoted."""
    try:
        if yaml.safe_load(f"k: {text}") == {"k": text}:
            return text
    except yaml.YAMLError:
        pass
    return json.dumps(text, ensure_ascii=False)


def dump(topo: Topology, description: str = "") -> str:
    """The YAML text of a topology, in the file format above (one edge per line)."""
    lines = [f"name: {topo.name}"]
    if description:
        lines.append(f"description: {_yaml_scalar(description)}")
    lines.append(f"agents: {topo.n_agents}")
    lines.append("edges:")
    lines += [f"  - [{i}, {j}]" for i, j in topo.edges]
    return "\n".join(lines) + "\n"
