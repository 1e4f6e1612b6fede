"""Sealed frames (protocol.auth): who may speak, and what a receiver drops, reason by reason."""

from __future__ import annotations

import hashlib
import hmac
import os

import msgpack
import numpy as np
import pytest

from protocol.auth import (
    MAX_FRAME,
    TAG_BYTES,
    Rejected,
    Sealer,
    SecretError,
    bus_credentials,
    load_secret,
    new_secret,
)
from protocol.keys import Keys
from protocol.messages import Action, Command, Control, Hello, Parameters, State

SECRET = bytes(range(32))
RUN = "r1"
K = Keys(RUN)


def params(agent: int = 1, value: float = 0.5) -> Parameters:
    return Parameters(epoch=0, agent=agent, episode=0, round=0, params={"critic/0.weight": np.full((2, 3), value)})


def reason(fn) -> str:
    with pytest.raises(Rejected) as info:
        fn()
    return info.value.reason


def test_a_sealed_frame_opens_bit_for_bit():
    sender, receiver = Sealer(SECRET, RUN, "agent/1", 3), Sealer(SECRET, RUN, "agent/2")
    frame, seq = sender.seal_numbered(params(value=0.1))
    message, env = receiver.open(frame, K.params(1))
    assert isinstance(message, Parameters) and message.agent == 1
    assert message.params["critic/0.weight"].tobytes() == np.full((2, 3), 0.1).tobytes()
    assert (env["from"], env["run"], env["inc"], env["seq"]) == ("agent/1", RUN, 3, seq)
    assert sender.seal_numbered(params())[1] == seq + 1
    # the tag is HMAC-SHA256 over the envelope, under a key derived from the secret
    key = hmac.new(SECRET, b"swarm/message-hmac", hashlib.sha256).digest()
    assert frame[-TAG_BYTES:] == hmac.new(key, frame[:-TAG_BYTES], hashlib.sha256).digest()


def test_tampering_or_another_secret_fails_authentication():
    frame = bytearray(Sealer(SECRET, RUN, "agent/1").seal(params()))
    receiver = Sealer(SECRET, RUN, "env")
    for i in (0, len(frame) // 2, len(frame) - 1):
        bad = bytearray(frame)
        bad[i] ^= 1
        assert reason(lambda: receiver.open(bytes(bad), K.params(1))) == "auth"
    forged = Sealer(os.urandom(32), RUN, "agent/1").seal(params())
    assert reason(lambda: receiver.open(forged, K.params(1))) == "auth"
    assert reason(lambda: receiver.open(b"", K.params(1))) == "auth"
    assert reason(lambda: receiver.open(b"\x00garbage", K.params(1))) == "auth"
    unsigned = msgpack.packb({"v": 2, "kind": "control", "body": {"command": "stop"}})
    assert reason(lambda: receiver.open(unsigned + bytes(32), K.control)) == "auth"


def test_the_same_secret_in_another_run_is_refused():
    frame = Sealer(SECRET, "other-run", "coordinator").seal(Control(command="stop"))
    assert reason(lambda: Sealer(SECRET, RUN, "env").open(frame, K.control)) == "run"


def test_senders_may_speak_only_on_their_own_keys_as_themselves():
    env = Sealer(SECRET, RUN, "env")
    agent1 = Sealer(SECRET, RUN, "agent/1")
    receiver = Sealer(SECRET, RUN, "agent/2")
    # agent 1 on agent 2's key, or on the environment's or the coordinator's
    assert reason(lambda: receiver.open(agent1.seal(params(1)), K.params(2))) == "sender"
    state = State(epoch=0, episode=0, t=0, positions=np.zeros((3, 2), dtype=np.int64), observation=np.zeros(3, dtype=np.float32))
    assert reason(lambda: receiver.open(agent1.seal(state), K.state)) == "sender"
    assert reason(lambda: receiver.open(agent1.seal(Control(command="stop")), K.control)) == "sender"
    # on its own key but in agent 3's name
    assert reason(lambda: receiver.open(agent1.seal(params(3)), K.params(1))) == "sender"
    assert reason(lambda: receiver.open(agent1.seal(Hello(role="env", pid=1, epoch=0)), K.hello)) == "sender"
    # tools send commands only; nobody else does
    assert reason(lambda: receiver.open(env.seal(Command(op="status")), K.command)) == "sender"
    tool = Sealer(SECRET, RUN, "tool")
    assert receiver.open(tool.seal(Command(op="status")), K.command)[0] == Command(op="status")
    assert reason(lambda: receiver.open(tool.seal(Hello(role="env", pid=1, epoch=0)), K.hello)) == "sender"
    assert receiver.open(env.seal(state), K.state)[0].t == 0
    with pytest.raises(ValueError):
        Sealer(SECRET, RUN, "intruder")


def test_key_ownership_table():
    root = K.root
    assert K.owner(K.control) == "coordinator"
    assert K.owner(K.state) == "env" == K.owner(K.episode)
    assert K.owner(K.action(7)) == "agent/7" == K.owner(K.report(7))
    assert K.owner(K.hello) == "*" and K.owner(K.command) == "tool"
    assert K.owner("swarm/other/control") is None
    assert K.owner(f"{root}/agent/x/params") is None
    # one spelling per agent: aliases of agent 1's key belong to nobody
    for alias in ("agent/01/params", "agent/+1/params", "agent/1 /params", "agent/1/params/x"):
        assert K.owner(f"{root}/{alias}") is None, alias
    assert K.kinds(K.control) == ("control", "release") and K.kinds(K.params("*")) == ("params",)


def test_replays_are_dropped_but_new_frames_and_new_incarnations_pass():
    sender, receiver = Sealer(SECRET, RUN, "agent/1"), Sealer(SECRET, RUN, "agent/2")
    first, second = sender.seal(params()), sender.seal(params())
    receiver.open(first, K.params(1))
    assert reason(lambda: receiver.open(first, K.params(1))) == "replay"
    receiver.open(second, K.params(1))
    assert reason(lambda: receiver.open(first, K.params(1))) == "replay"
    restarted = Sealer(SECRET, RUN, "agent/1", incarnation=1)
    receiver.open(restarted.seal(params()), K.params(1))


def test_oversized_and_invalid_bodies():
    receiver = Sealer(SECRET, RUN, "agent/2")
    assert reason(lambda: receiver.open(b"\x00" * (MAX_FRAME + 1), K.params(1))) == "size"
    agent1 = Sealer(SECRET, RUN, "agent/1")
    for bad in (np.nan, np.inf, -np.inf):
        assert reason(lambda: receiver.open(agent1.seal(params(value=bad)), K.params(1))) == "schema"
    assert reason(lambda: receiver.open(agent1.seal(Action(epoch=0, agent=1, episode=0, t=0, action=4)), K.params(1), (Parameters,))) == "schema"
    with pytest.raises(ValueError):
        Action(epoch=0, agent=1, episode=0, t=0, action=-1)


def test_what_only_the_receiver_can_judge_is_its_check():
    """The wire knows no action space or agent count: the environment refuses an action outside
    0..4 or of an agent the run does not have; the agent a release or a state that is not of its run."""
    from types import SimpleNamespace

    from agent.process import AgentShell
    from environment.process import EnvironmentShell
    from protocol.messages import ProtocolError, Release

    env = SimpleNamespace(cfg=SimpleNamespace(agents=3))
    EnvironmentShell.check_action(env, Action(epoch=0, agent=2, episode=0, t=0, action=4))
    for bad in (Action(epoch=0, agent=1, episode=0, t=0, action=5), Action(epoch=0, agent=3, episode=0, t=0, action=0)):
        with pytest.raises(ProtocolError):
            EnvironmentShell.check_action(env, bad)
    agent = SimpleNamespace(cfg=SimpleNamespace(agents=3))
    good = Release(episode=0, epoch=0, behaviours=["cooperative", "greedy", "cooperative"], topology_name="t", edges=[(0, 1), (1, 2)])
    AgentShell.check_release(agent, good)
    for bad in (good.model_copy(update={"behaviours": ["cooperative"] * 2}),
                good.model_copy(update={"behaviours": ["cooperative", "sneaky", "cooperative"]}),
                good.model_copy(update={"edges": [(0, 3)]}), good.model_copy(update={"edges": [(1, 1)]})):
        with pytest.raises(ProtocolError):
            AgentShell.check_release(agent, bad)
    state = State(epoch=0, episode=0, t=1, positions=np.zeros(3, dtype=np.int64), observation=np.zeros(3, dtype=np.float32),
                  rewards=np.zeros(3))
    AgentShell.check_state(agent, state)
    for bad in (state.model_copy(update={"positions": np.zeros(4, dtype=np.int64)}), state.model_copy(update={"rewards": None}),
                state.model_copy(update={"observation": np.zeros((3, 1), dtype=np.float32)})):
        with pytest.raises(ProtocolError):
            AgentShell.check_state(agent, bad)


def test_secret_files(tmp_path):
    path = tmp_path / "run.key"
    secret = new_secret(path)
    assert len(secret) == 32 and oct(path.stat().st_mode & 0o777) == "0o600"
    assert load_secret(path) == secret
    with pytest.raises(SecretError, match="exists already"):
        new_secret(path)
    path.chmod(0o644)
    with pytest.raises(SecretError, match="chmod 600"):
        load_secret(path)
    with pytest.raises(SecretError, match="swarm secret"):
        load_secret(tmp_path / "missing")
    short = tmp_path / "short"
    short.write_text("abcd\n")
    short.chmod(0o600)
    with pytest.raises(SecretError, match="too short"):
        load_secret(short)
    user, password = bus_credentials(secret)
    assert (user, password) == bus_credentials(secret) and password != secret.hex()
    assert bus_credentials(os.urandom(32))[1] != password


def test_neighbours_parameters_must_fit_the_agents_networks():
    from types import SimpleNamespace

    from agent.learner import make_learner
    from agent.networks import get_params
    from agent.process import AgentShell, parameter_spec
    from config import RunConfig
    from protocol.messages import ProtocolError
    from topologies.weights import metropolis_weights

    for schedule in ("episode", "step"):
        cfg = RunConfig(agents=3, learning={"schedule": schedule})
        learner = make_learner(cfg, metropolis_weights(3, [(0, 1), (1, 2), (0, 2)]), 0)
        shell = SimpleNamespace(spec=parameter_spec(learner, schedule))
        critic = {f"critic/{k}": v for k, v in get_params(learner.critic).items()}
        reward = {f"reward/{k}": v for k, v in get_params(learner.reward_net).items()}
        rounds = [reward, critic] if schedule == "episode" else [{**reward, **critic}]

        def msg(p):
            return Parameters(epoch=0, agent=1, episode=0, round=0, params=p)

        for good in rounds:
            AgentShell.check_params(shell, msg(good))
        name = next(iter(rounds[0]))
        bad = [
            {**rounds[0], name: np.zeros((1, 1))},  # a wrong shape
            {**rounds[0], name: rounds[0][name].astype(np.float16)},  # a wrong dtype
            {**rounds[0], "critic/extra": np.zeros(1)},  # a network it does not have
            {k: v for k, v in rounds[0].items() if k != name},  # one array missing
        ]
        for p in bad:
            with pytest.raises(ProtocolError):
                AgentShell.check_params(shell, msg(p))


def test_a_join_in_another_roles_name_is_refused():
    from protocol.messages import Join

    frame = Sealer(SECRET, RUN, "agent/1").seal(Join(role="agent/2", pid=1))
    assert reason(lambda: Sealer(SECRET, RUN, "coordinator").open(frame, K.join, (Join,))) == "sender"
    ok = Sealer(SECRET, RUN, "agent/2").seal(Join(role="agent/2", pid=1))
    assert Sealer(SECRET, RUN, "coordinator").open(ok, K.join, (Join,))[1]["from"] == "agent/2"


def sealed_body(sender: Sealer, kind: str, body: dict) -> bytes:
    """A frame sealed with the run's key around a body no honest sender would make."""
    from protocol.auth import SCHEMA_VERSION

    payload = msgpack.packb({"v": SCHEMA_VERSION, "kind": kind, "run": RUN, "from": sender.sender, "inc": 0,
                             "seq": 10**6, "body": body}, use_bin_type=True)
    return payload + hmac.new(sender._key, payload, hashlib.sha256).digest()


@pytest.mark.parametrize("array", [
    {"dtype": "<f4", "shape": [{}], "data": b""},          # used to raise TypeError in Zenoh's thread
    {"dtype": {}, "shape": [1], "data": b"\x00" * 4},
    {"dtype": "<f4", "shape": [True], "data": b"\x00" * 4},
    {"dtype": "<f4", "shape": [-1], "data": b""},
    {"dtype": "<f4", "shape": [2**40, 2**40], "data": b""},
    {"dtype": "no-such-dtype", "shape": [1], "data": b"\x00" * 4},
    {"dtype": "<f4", "shape": [1] * 9, "data": b"\x00" * 4},
    {"dtype": "<f4", "shape": "1", "data": b"\x00" * 4},
])
def test_garbage_arrays_in_an_authentic_frame_are_schema_rejections(array):
    receiver = Sealer(SECRET, RUN, "agent/2")
    agent1 = Sealer(SECRET, RUN, "agent/1")
    body = params().model_dump()
    body["params"] = {"critic/0.weight": array}
    assert reason(lambda: receiver.open(sealed_body(agent1, "params", body), K.params(1))) == "schema"


def test_the_forged_frame_helper_opens_when_its_body_is_valid():
    """(So that the schema rejections above are the arrays' doing, not the helper's.)"""
    receiver = Sealer(SECRET, RUN, "agent/2")
    message, _ = receiver.open(sealed_body(Sealer(SECRET, RUN, "agent/1"), "params", params().model_dump()), K.params(1))
    assert isinstance(message, Parameters) and message.agent == 1
    np.testing.assert_array_equal(message.params["critic/0.weight"], params().params["critic/0.weight"])
