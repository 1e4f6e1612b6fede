"""Topology files: the loader's rejections, the shipped graphs, the generators and ``swarm topology``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import assert_one_line_error

from consensus_swarm.topologies import (
    GENERATORS,
    SHIPPED,
    TopologyError,
    complete,
    dump,
    line,
    load_topology,
    random_connected,
    ring,
    shipped_names,
    star,
)
from consensus_swarm.topologies.weights import metropolis_weights

GOOD = "agents: 4\nedges:\n  - [0, 1]\n  - [1, 2]\n  - [2, 3]\n"

BAD_FILES = {
    "unparsable YAML": ("agents: [4\nedges:\n  - [0, 1]\n", "not valid YAML"),
    "tab-indented YAML": ("agents: 4\nedges:\n\t- [0, 1]\n", "not valid YAML"),
    "empty file": ("", "mapping"),
    "a list, not a mapping": ("- [0, 1]\n- [1, 2]\n", "mapping"),
    "unknown key": (GOOD + "weights: [[1]]\n", "unknown key"),
    "misspelt key": ("agent: 4\nedges:\n  - [0, 1]\n", "unknown key"),
    "missing edges": ("agents: 4\n", "missing key 'edges'"),
    "missing agents": ("edges:\n  - [0, 1]\n", "missing key 'agents'"),
    "id too large": ("agents: 3\nedges:\n  - [0, 1]\n  - [1, 3]\n", "outside 0..2"),
    "negative id": ("agents: 3\nedges:\n  - [0, 1]\n  - [-1, 2]\n", "outside 0..2"),
    "self loop": ("agents: 3\nedges:\n  - [0, 1]\n  - [1, 2]\n  - [2, 2]\n", "self loop"),
    "duplicate edge": ("agents: 3\nedges:\n  - [0, 1]\n  - [1, 2]\n  - [1, 0]\n", "duplicates"),
    "repeated edge": ("agents: 3\nedges:\n  - [0, 1]\n  - [1, 2]\n  - [1, 2]\n", "duplicates"),
    "disconnected": ("agents: 4\nedges:\n  - [0, 1]\n  - [2, 3]\n", "disconnected"),
    "isolated agent": ("agents: 3\nedges:\n  - [0, 1]\n", "disconnected"),
    "edge not a pair": ("agents: 3\nedges:\n  - [0, 1, 2]\n", "pair"),
    "float id": ("agents: 3\nedges:\n  - [0, 1.5]\n  - [1, 2]\n", "pair"),
    "string id": ("agents: 3\nedges:\n  - [0, a]\n  - [1, 2]\n", "pair"),
    "edges not a list": ("agents: 3\nedges: 0-1\n", "list"),
    "zero agents": ("agents: 0\nedges: []\n", "positive integer"),
    "agents not an int": ("agents: five\nedges: []\n", "positive integer"),
}


def write(tmp_path: Path, text: str, name: str = "graph.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def assert_one_line_naming(exc: Exception, path: Path, needle: str) -> None:
    msg = str(exc)
    assert "\n" not in msg, msg
    assert str(path) in msg, msg
    assert needle in msg, msg


def test_the_good_file_loads(tmp_path):
    topo = load_topology(write(tmp_path, GOOD))
    assert topo.n_agents == 4
    assert topo.edges == ((0, 1), (1, 2), (2, 3))
    assert topo.name == "graph"  # defaults to the file name


@pytest.mark.parametrize("text,needle", BAD_FILES.values(), ids=BAD_FILES.keys())
def test_bad_files_are_rejected_with_one_line_naming_the_file(tmp_path, text, needle):
    path = write(tmp_path, text)
    with pytest.raises(TopologyError) as info:
        load_topology(path)
    assert_one_line_naming(info.value, path, needle)


def test_agent_count_mismatch(tmp_path):
    path = write(tmp_path, GOOD)
    assert load_topology(path, n_agents=4).n_agents == 4
    with pytest.raises(TopologyError) as info:
        load_topology(path, n_agents=5)
    assert_one_line_naming(info.value, path, "4 agents")
    assert "5" in str(info.value)


def test_missing_file_or_unknown_name(tmp_path):
    with pytest.raises(TopologyError) as info:
        load_topology(tmp_path / "nope.yaml")
    assert_one_line_naming(info.value, tmp_path / "nope.yaml", "no such topology")
    with pytest.raises(TopologyError, match="ring-5"):  # lists the shipped graphs
        load_topology("no-such-graph")


def test_binary_file_is_rejected(tmp_path):
    path = tmp_path / "graph.yaml"
    path.write_bytes(b"\xff\xfe\x00agents")
    with pytest.raises(TopologyError) as info:
        load_topology(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


@pytest.mark.parametrize("name", shipped_names())
def test_shipped_graphs_load(name):
    topo = load_topology(name)
    same = load_topology(SHIPPED / f"{name}.yaml")
    assert topo == same
    assert topo.name == name
    assert topo.n_agents == int(name.rsplit("-", 1)[1])
    kind = name.rsplit("-", 1)[0]
    text = yaml.safe_load((SHIPPED / f"{name}.yaml").read_text())
    assert set(text) <= {"name", "description", "agents", "edges"}
    # each shipped graph is the generator's graph it says it is
    if kind == "random":
        assert "p=0.2" in topo.description and f"seed {topo.n_agents}" in topo.description
        expected = random_connected(topo.n_agents, p=0.2, seed=topo.n_agents)
    else:
        expected = GENERATORS[kind](topo.n_agents)
    assert topo.edges == expected.edges


@pytest.mark.parametrize(
    "topo,n_edges",
    [(complete(6), 15), (ring(6), 6), (star(6), 5), (line(6), 5), (ring(2), 1), (complete(2), 1)],
    ids=["complete", "ring", "star", "line", "ring-2", "complete-2"],
)
def test_generators(topo, n_edges):
    assert len(topo.edges) == n_edges
    assert all(i < j for i, j in topo.edges)


@pytest.mark.parametrize("seed", range(5))
def test_random_graphs_are_connected_and_seeded(seed):
    a = random_connected(12, p=0.05, seed=seed)
    assert a == random_connected(12, p=0.05, seed=seed)
    assert len(a.edges) >= 11  # at least a spanning tree; validate() checked connectivity


@pytest.mark.parametrize("description", ["", "plain words", "colon: inside", "# hash", "quote \" and 'single'"])
def test_dump_round_trips(tmp_path, description):
    topo = random_connected(7, p=0.3, seed=2)
    path = write(tmp_path, dump(topo, description))
    back = load_topology(path)
    assert back.edges == topo.edges and back.n_agents == 7 and back.name == topo.name
    assert back.description == description


# ---------------------------------------------------------------------- CLI
def test_topology_show_text(swarm):
    result = swarm.ok("topology", "show", "star-5")
    out = result.stdout
    assert "star-5: 5 agents, 4 edges" in out
    assert "edges: 0-1 0-2 0-3 0-4" in out
    assert "degree: 0:4 1:1 2:1 3:1 4:1" in out
    rows = [line.split() for line in out.splitlines()[-6:-1]]
    assert [r[0] for r in rows] == ["0", "1", "2", "3", "4"]
    assert out.splitlines()[-1].startswith("max_trim: 0 ")  # a star is only 1-robust
    np.testing.assert_allclose(np.array([[float(x) for x in r[1:]] for r in rows]), load_topology("star-5").weights, atol=5e-5)


@pytest.mark.parametrize("name", ["complete-5", "ring-5", "line-5", "random-10"])
def test_topology_show_json(swarm, name, tmp_path):
    # by name and by path
    for spec in (name, str(SHIPPED / f"{name}.yaml")):
        data = json.loads(swarm.ok("topology", "show", spec, "--json").stdout)
        topo = load_topology(name)
        assert data["name"] == name
        assert data["agents"] == topo.n_agents
        assert [tuple(e) for e in data["edges"]] == list(topo.edges)
        assert isinstance(data["weights"], list) and all(isinstance(r, list) for r in data["weights"])
        assert len(data["weights"]) == topo.n_agents
        np.testing.assert_array_equal(np.array(data["weights"]), metropolis_weights(topo.n_agents, topo.edges))
        assert data["degrees"] == [sum(i in e for e in topo.edges) for i in range(topo.n_agents)]


@pytest.mark.parametrize("kind", list(GENERATORS))
def test_topology_generate_writes_a_loadable_file(swarm, tmp_path, kind):
    out = tmp_path / f"{kind}.yaml"
    args = ["topology", "generate", kind, "--agents", "6", "-o", str(out)]
    if kind == "random":
        args += ["--p", "0.4", "--seed", "3"]
    swarm.ok(*args)
    topo = load_topology(out, n_agents=6)
    expected = random_connected(6, p=0.4, seed=3) if kind == "random" else GENERATORS[kind](6)
    assert topo.edges == expected.edges
    # the JSON view of the written file agrees
    data = json.loads(swarm.ok("topology", "show", str(out), "--json").stdout)
    np.testing.assert_array_equal(np.array(data["weights"]), expected.weights)


def test_topology_generate_to_stdout(swarm, tmp_path):
    text = swarm.ok("topology", "generate", "ring", "--agents", "4").stdout
    path = write(tmp_path, text)
    assert load_topology(path).edges == ring(4).edges


def test_topology_generate_unknown_kind(swarm):
    assert_one_line_error(swarm("topology", "generate", "torus", "--agents", "4"), "torus")


@pytest.mark.parametrize("text,needle", [BAD_FILES[k] for k in ("unparsable YAML", "unknown key", "self loop", "disconnected")],
                         ids=["yaml", "key", "loop", "disconnected"])
def test_topology_show_bad_file(swarm, tmp_path, text, needle):
    path = write(tmp_path, text)
    for extra in ([], ["--json"]):
        result = swarm("topology", "show", str(path), *extra)
        assert_one_line_error(result, str(path), needle)
        assert result.stdout == ""


def test_topology_show_missing_file(swarm, tmp_path):
    assert_one_line_error(swarm("topology", "show", str(tmp_path / "missing.yaml")), "missing.yaml")
