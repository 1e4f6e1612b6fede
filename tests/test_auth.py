"""Sealed frames (protocol.auth): who may speak, in whose name, and what a receiver drops, reason by reason."""

from __future__ import annotations

import hashlib
import hmac
import os

import msgpack
import numpy as np
import pytest

from consensus_swarm.protocol.auth import (
    INCARNATIONS_KEPT,
    MAX_FRAME,
    TAG_BYTES,
    Credentials,
    Rejected,
    Sealer,
    SecretError,
    bus_credentials,
    load_secret,
    new_secret,
)
from consensus_swarm.protocol.keys import Keys
from consensus_swarm.protocol.messages import Action, Command, Control, Hello, Parameters, State

SECRET = bytes(range(32))
RUN = "r1"
N = 4
K = Keys(RUN)


def sealer(role: str, inc: int = 0, *, run: str = RUN, secret: bytes = SECRET) -> Sealer:
    """The sealer of a process holding ``role``'s credentials (and nothing else)."""
    return Sealer(Credentials.issue(secret, run, role, N), inc)


def params(agent: int = 1, value: float = 0.5) -> Parameters:
    return Parameters(epoch=0, agent=agent, episode=0, round=0, params={"critic/0.weight": np.full((2, 3), value)})


def reason(fn) -> str:
    with pytest.raises(Rejected) as info:
        fn()
    return info.value.reason


def test_a_sealed_frame_opens_bit_for_bit():
    sender, receiver = sealer("agent/1", 3), sealer("agent/2")
    frame, seq = sender.seal_numbered(params(value=0.1), K.params(1))
    message, env = receiver.open(frame, K.params(1))
    assert isinstance(message, Parameters) and message.agent == 1
    assert message.params["critic/0.weight"].tobytes() == np.full((2, 3), 0.1).tobytes()
    assert (env["from"], env["run"], env["key"], env["inc"], env["seq"]) == ("agent/1", RUN, K.params(1), 3, seq)
    assert sender.seal_numbered(params(), K.params(1))[1] == seq + 1


def mac(key: bytes, data: bytes) -> bytes:
    return hmac.new(key, data, hashlib.sha256).digest()


def tag_of(key: bytes, payload: bytes) -> bytes:
    """The frame tag, written out from its definition: keyed BLAKE2b-128 of SHA-256(payload)."""
    return hashlib.blake2b(hashlib.sha256(payload).digest(), key=key, digest_size=TAG_BYTES).digest()


def test_the_frame_carries_one_tag_per_reader_under_the_directed_keys():
    """frame = msgpack([from, payload, {reader: tag}]), tag = BLAKE2b-128(SHA-256(payload), key=K_{from->reader}),
    K_{a->b} = HMAC(R_b, "swarm/from/a"), R_b = HMAC(master, "swarm/receive/<run>/b")."""
    frame = sealer("agent/1").seal(params(), K.params(1))
    sender, payload, tags = msgpack.unpackb(frame, raw=False)
    assert sender == "agent/1" and set(tags) == {"agent/0", "agent/2", "agent/3"}  # the readers of params: the other agents
    for reader, tag in tags.items():
        receive = mac(SECRET, f"swarm/receive/{RUN}/{reader}".encode())
        assert tag == tag_of(mac(receive, b"swarm/from/agent/1"), payload)
    assert msgpack.unpackb(payload, raw=False)["from"] == "agent/1"
    # a hello is read by the coordinator; an action by the environment alone, a state by every
    # agent (both in the lockstep layout: one tag per reader, test_lockstep_frames_carry_a_tag_per_reader)
    assert set(msgpack.unpackb(sealer("env").seal(Hello(role="env", pid=1, epoch=0), K.hello))[2]) == {"coordinator"}


def lockstep_tags(frame: bytes) -> dict[int, bytes]:
    """The tags of a lockstep frame by reader code, read from its definition (protocol/lockstep.py)."""
    count = int.from_bytes(frame[-2:], "little")
    start = len(frame) - 2 - 20 * count
    return {
        int.from_bytes(frame[start + 20 * k : start + 20 * k + 4], "little", signed=True): frame[
            start + 20 * k + 4 : start + 20 * k + 20
        ]
        for k in range(count)
    }


def same_state(a: State, b: State) -> bool:
    arrays = ("positions", "observation", "rewards")
    return all(getattr(a, f) == getattr(b, f) for f in ("epoch", "episode", "t", "terminated", "truncated")) and all(
        (getattr(a, f) is None and getattr(b, f) is None) or (
            getattr(a, f).dtype == getattr(b, f).dtype and getattr(a, f).tobytes() == getattr(b, f).tobytes()) for f in arrays)


def test_lockstep_frames_carry_a_tag_per_reader():
    """A state and an action in the lockstep layout: ``body || (reader, tag)* || count``, tag =
    BLAKE2b-128(body, key=K_{from->reader}); the body names the sender (-1: the environment)."""
    state = State(epoch=2, episode=3, t=4, positions=np.arange(N, dtype=np.int64), observation=np.ones(N, dtype=np.float32),
                  rewards=np.full(N, -2.0), truncated=True)
    frame = sealer("env").seal(state, K.state)
    assert frame[:4] == b"SWL\x04"
    tags = lockstep_tags(frame)
    assert set(tags) == set(range(N))  # the readers of the state: every agent
    body = frame[:len(frame) - 2 - 20 * N]
    assert int.from_bytes(body[8:12], "little", signed=True) == -1
    for i, tag in tags.items():
        receive = mac(SECRET, f"swarm/receive/{RUN}/agent/{i}".encode())
        assert tag == hashlib.blake2b(body, key=mac(receive, b"swarm/from/env"), digest_size=TAG_BYTES).digest()
    got, env = sealer("agent/2").open(frame, K.state)
    assert same_state(got, state) and (env["from"], env["kind"]) == ("env", "state")
    first = State(epoch=0, episode=0, t=0, positions=np.zeros(N, dtype=np.int64), observation=np.zeros(N, dtype=np.float32))
    assert same_state(sealer("agent/0").open(sealer("env").seal(first, K.state), K.state)[0], first)
    action = sealer("agent/1").seal(Action(epoch=0, agent=1, episode=0, t=7, action=3), K.action(1))
    assert set(lockstep_tags(action)) == {-1}
    assert sealer("env").open(action, K.action(1))[0] == Action(epoch=0, agent=1, episode=0, t=7, action=3)


def test_what_a_receiver_drops_of_lockstep_frames():
    """Reason by reason, as for the other frames: tampered or forged (auth), on another key or
    again (replay), on a key that is not the sender's (sender), of the wrong length, NaN, or in
    msgpack (schema)."""
    env, agent1, receiver = sealer("env"), sealer("agent/1"), sealer("agent/2")
    state = State(epoch=0, episode=0, t=1, positions=np.zeros(N, dtype=np.int64), observation=np.zeros(N, dtype=np.float32),
                  rewards=np.zeros(N))
    frame = env.seal(state, K.state)
    for i in (0, 10, 40, len(frame) - 30):
        bad = bytearray(frame)
        bad[i] ^= 1
        assert reason(lambda: receiver.open(bytes(bad), K.state)) == "auth", i
    assert reason(lambda: receiver.open(frame[:-2] + b"\x00\x00", K.state)) == "auth"  # no tags at all
    assert reason(lambda: sealer("coordinator").open(frame, K.state)) == "auth"  # not sealed for it
    assert reason(lambda: receiver.open(frame, K.action(1))) == "replay"
    receiver.open(frame, K.state)
    assert reason(lambda: receiver.open(frame, K.state)) == "replay"
    everyone = [f"agent/{i}" for i in range(N)] + ["env"]
    assert reason(lambda: receiver.open(agent1.seal(state, K.state, to=everyone[:1] + everyone[2:]), K.state)) == "sender"
    # agent 1 re-tags the environment's body with its own key: the body names the environment
    body = frame[:len(frame) - 2 - 20 * N]
    retagged = (
        body
        + (2).to_bytes(4, "little")
        + hashlib.blake2b(body, key=Credentials.issue(SECRET, RUN, "agent/1", N).send["agent/2"], digest_size=TAG_BYTES).digest()
        + (1).to_bytes(2, "little")
    )
    assert reason(lambda: sealer("agent/2").open(retagged, K.state)) == "auth"
    # a body cut short, tagged with the environment's own key: the length is wrong
    short = body[:-8]
    env_key = Credentials.issue(SECRET, RUN, "env", N).send["agent/2"]
    cut = (
        short
        + (2).to_bytes(4, "little")
        + hashlib.blake2b(short, key=env_key, digest_size=TAG_BYTES).digest()
        + (1).to_bytes(2, "little")
    )
    assert reason(lambda: sealer("agent/2").open(cut, K.state)) == "schema"
    nan = state.model_copy(update={"rewards": np.full(N, np.nan)})
    assert reason(lambda: receiver.open(env.seal(nan, K.state), K.state)) == "schema"
    old = Sealer(Credentials.issue(SECRET, RUN, "env", N), lockstep_layout=False)
    assert reason(lambda: receiver.open(old.seal(state, K.state), K.state)) == "schema"
    assert same_state(Sealer(Credentials.issue(SECRET, RUN, "agent/3", N), lockstep_layout=False).open(
        old.seal(state, K.state), K.state)[0], state)


def test_tampering_or_another_secret_fails_authentication():
    frame = sealer("agent/1").seal(params(), K.params(1))
    receiver = sealer("agent/2")
    _, payload, tags = msgpack.unpackb(frame, raw=False)
    for i in (0, len(payload) // 2, len(payload) - 1):
        bad = bytearray(payload)
        bad[i] ^= 1
        assert reason(lambda: receiver.open(msgpack.packb(["agent/1", bytes(bad), tags]), K.params(1))) == "auth"
    forged = sealer("agent/1", secret=os.urandom(32)).seal(params(), K.params(1))
    assert reason(lambda: receiver.open(forged, K.params(1))) == "auth"
    assert reason(lambda: receiver.open(b"", K.params(1))) == "auth"
    assert reason(lambda: receiver.open(b"\x00garbage", K.params(1))) == "auth"
    unsigned = msgpack.packb({"v": 2, "kind": "control", "body": {"command": "stop"}})
    assert reason(lambda: receiver.open(unsigned + bytes(32), K.control)) == "auth"
    # a frame sealed for others only
    action = sealer("agent/1").seal(Action(epoch=0, agent=1, episode=0, t=0, action=1), K.action(1))
    assert reason(lambda: receiver.open(action, K.action(1))) == "auth"


def test_the_same_secret_in_another_run_is_refused():
    frame = sealer("coordinator", run="other-run").seal(Control(command="stop"), K.control)
    assert reason(lambda: sealer("env").open(frame, K.control)) == "auth"  # the keys are the run's own


def test_nobody_can_seal_in_another_roles_name_with_its_own_credentials():
    """What the malicious agent holds (its own credentials) makes no frame that another process
    accepts as the coordinator's, the environment's or another agent's."""
    agent1 = Credentials.issue(SECRET, RUN, "agent/1", N)
    env = sealer("env")
    stop = Control(command="stop", reason="forged")
    for victim, key, message, reader in (
        ("coordinator", K.control, stop, env),
        ("env", K.state, State(epoch=0, episode=0, t=0, positions=np.zeros(N, dtype=np.int64),
                               observation=np.zeros(N, dtype=np.float32)), sealer("agent/2")),
        ("agent/2", K.params(2), params(2), sealer("agent/3")),
        ("agent/2", K.action(2), Action(epoch=0, agent=2, episode=0, t=0, action=0), env),
    ):
        # 1. a frame that names the victim, sealed with every key agent 1 holds
        forger = Sealer(Credentials(RUN, victim, N, agent1.bus_password, agent1.receive, {
            r: agent1.send.get(r, agent1.receive) for r in Credentials.issue(SECRET, RUN, victim, N).send}))
        assert reason(lambda: reader.open(forger.seal(message, key), key)) == "auth", victim
        # 2. a payload in the victim's name that agent 1 seals, correctly, as its own (in the
        # lockstep layout the sender is inside the body its tag covers: test_what_a_receiver_drops_of_lockstep_frames)
        if isinstance(message, (State, Action)):
            continue
        payload = msgpack.unpackb(forger.seal(message, key), raw=False)[1]
        tag = tag_of(agent1.send[reader.sender], payload)
        frame = msgpack.packb(["agent/1", payload, {reader.sender: tag}])
        assert reason(lambda: reader.open(frame, key)) == "sender", victim
    # 3. agent 1 in its own name, on keys that are not its own
    mine = Sealer(agent1)
    assert reason(lambda: sealer("agent/2").open(mine.seal(params(1), K.params(2)), K.params(2))) == "sender"
    assert reason(lambda: env.open(mine.seal(stop, K.control, to=["env"]), K.control)) == "sender"


def test_a_forged_high_sequence_number_cannot_silence_another_sender():
    """The probe of the review: a frame in agent 1's name with sequence number 2**64-1 made every
    receiver drop agent 1's later frames as replays. Now only agent 1 can seal as agent 1."""
    receiver, insider = sealer("agent/2"), Credentials.issue(SECRET, RUN, "agent/3", N)
    impostor = Sealer(Credentials(RUN, "agent/1", N, insider.bus_password, insider.receive, {
        r: insider.send.get(r, insider.receive) for r in insider.send}))
    impostor._seq = iter([2**64 - 1])
    assert reason(lambda: receiver.open(impostor.seal(params(1), K.params(1)), K.params(1))) == "auth"
    honest = sealer("agent/1")
    for _ in range(3):
        assert receiver.open(honest.seal(params(1), K.params(1)), K.params(1))[0].agent == 1


def test_a_frame_taken_from_one_key_is_refused_on_another():
    agent1, receiver = sealer("agent/1"), sealer("agent/2")
    frame = agent1.seal(params(1), K.params(1))
    assert reason(lambda: receiver.open(frame, K.report(1))) == "replay"
    assert receiver.open(frame, K.params(1))[0].agent == 1


def test_senders_may_speak_only_on_their_own_keys_as_themselves():
    env, agent1, receiver = sealer("env"), sealer("agent/1"), sealer("agent/2")
    everyone = [f"agent/{i}" for i in range(N)] + ["env", "coordinator"]

    def seal(s: Sealer, m, key):
        return s.seal(m, key, to=[r for r in everyone if r in s.credentials.send])

    # agent 1 on agent 2's key, or on the environment's or the coordinator's
    assert reason(lambda: receiver.open(seal(agent1, params(1), K.params(2)), K.params(2))) == "sender"
    state = State(epoch=0, episode=0, t=0, positions=np.zeros(N, dtype=np.int64), observation=np.zeros(N, dtype=np.float32))
    assert reason(lambda: receiver.open(seal(agent1, state, K.state), K.state)) == "sender"
    assert reason(lambda: receiver.open(seal(agent1, Control(command="stop"), K.control), K.control)) == "sender"
    # on its own key but in agent 3's name
    assert reason(lambda: receiver.open(seal(agent1, params(3), K.params(1)), K.params(1))) == "sender"
    coordinator = sealer("coordinator")
    assert reason(lambda: coordinator.open(agent1.seal(Hello(role="env", pid=1, epoch=0), K.hello), K.hello)) == "sender"
    # operators send commands only; nobody else does
    assert reason(lambda: coordinator.open(env.seal(Command(op="status"), K.command, to=["coordinator"]), K.command)) == "sender"
    operator = sealer("operator")
    assert coordinator.open(operator.seal(Command(op="status"), K.command), K.command)[0] == Command(op="status")
    assert reason(lambda: coordinator.open(operator.seal(Hello(role="env", pid=1, epoch=0), K.hello), K.hello)) == "sender"
    assert receiver.open(env.seal(state, K.state), K.state)[0].t == 0
    with pytest.raises(ValueError):
        Credentials.issue(SECRET, RUN, "intruder", N)
    with pytest.raises(ValueError, match="agents 0..3"):
        Credentials.issue(SECRET, RUN, "agent/4", N)


def test_key_ownership_table():
    root = K.root
    assert K.owner(K.control) == "coordinator"
    assert K.owner(K.state) == "env" == K.owner(K.episode)
    assert K.owner(K.action(7)) == "agent/7" == K.owner(K.report(7))
    assert K.owner(K.hello) == "*" and K.owner(K.command) == "operator"
    assert K.owner("swarm/other/control") is None
    assert K.owner(f"{root}/agent/x/params") is None
    # one spelling per agent: aliases of agent 1's key belong to nobody
    for alias in ("agent/01/params", "agent/+1/params", "agent/1 /params", "agent/1/params/x"):
        assert K.owner(f"{root}/{alias}") is None, alias
    assert K.kinds(K.control) == ("control", "release") and K.kinds(K.params("*")) == ("params",)
    assert K.readers(K.action(3)) == ("env",) and K.readers(K.state) == ("agents",) and K.readers(K.command) == ("coordinator",)


def test_replays_are_dropped_but_new_frames_and_new_incarnations_pass():
    sender, receiver = sealer("agent/1"), sealer("agent/2")
    first, second = sender.seal(params(), K.params(1)), sender.seal(params(), K.params(1))
    receiver.open(first, K.params(1))
    assert reason(lambda: receiver.open(first, K.params(1))) == "replay"
    receiver.open(second, K.params(1))
    assert reason(lambda: receiver.open(first, K.params(1))) == "replay"
    restarted = sealer("agent/1", 1)
    receiver.open(restarted.seal(params(), K.params(1)), K.params(1))


def test_the_replay_state_is_bounded_per_sender():
    """An insider that seals its own frames under ever new incarnation numbers makes its receivers
    keep no more than INCARNATIONS_KEPT of them; an incarnation older than those kept is refused."""
    receiver = sealer("agent/2")
    for inc in range(1, 200):
        receiver.open(sealer("agent/1", inc).seal(params(), K.params(1)), K.params(1))
    assert sum(len(v) for v in receiver._last.values()) == INCARNATIONS_KEPT
    assert reason(lambda: receiver.open(sealer("agent/1", 5).seal(params(), K.params(1)), K.params(1))) == "replay"
    receiver.open(sealer("agent/1", 500).seal(params(), K.params(1)), K.params(1))


def test_oversized_and_invalid_bodies():
    receiver = sealer("agent/2")
    assert reason(lambda: receiver.open(b"\x00" * (MAX_FRAME + 1), K.params(1))) == "size"
    agent1 = sealer("agent/1")
    for bad in (np.nan, np.inf, -np.inf):
        assert reason(lambda: receiver.open(agent1.seal(params(value=bad), K.params(1)), K.params(1))) == "schema"
    action = agent1.seal(Action(epoch=0, agent=1, episode=0, t=0, action=4), K.params(1))
    assert reason(lambda: receiver.open(action, K.params(1), (Parameters,))) == "schema"
    with pytest.raises(ValueError):
        Action(epoch=0, agent=1, episode=0, t=0, action=-1)


def test_what_only_the_receiver_can_judge_is_its_check():
    """The wire knows no action space or agent count: the environment refuses an action outside
    0..4 or of an agent the run does not have; the agent a release or a state that is not of its run."""
    from types import SimpleNamespace

    from consensus_swarm.environment.world import AgentSpace, Spaces
    from consensus_swarm.processes.agent import AgentShell
    from consensus_swarm.processes.environment import EnvironmentShell
    from consensus_swarm.protocol.messages import ProtocolError, Release

    env = SimpleNamespace(cfg=SimpleNamespace(agents=3), spaces=Spaces(3, 5, 3, 3, shared=True))
    EnvironmentShell.check_action(env, Action(epoch=0, agent=2, episode=0, t=0, action=4))
    for bad in (Action(epoch=0, agent=1, episode=0, t=0, action=5), Action(epoch=0, agent=3, episode=0, t=0, action=0)):
        with pytest.raises(ProtocolError):
            EnvironmentShell.check_action(env, bad)
    # unlike agents: each agent's actions are its own space's
    unlike = (AgentSpace("a", 2, 3), AgentSpace("b", 4, 5), AgentSpace("c", 1, 2))
    env = SimpleNamespace(cfg=SimpleNamespace(agents=3), spaces=Spaces(3, 5, 4, 7, names=("a", "b", "c"), unlike=unlike))
    EnvironmentShell.check_action(env, Action(epoch=0, agent=1, episode=0, t=0, action=4))
    for bad in (Action(epoch=0, agent=0, episode=0, t=0, action=3), Action(epoch=0, agent=2, episode=0, t=0, action=2)):
        with pytest.raises(ProtocolError, match=f"agent {bad.agent}: its actions are"):
            EnvironmentShell.check_action(env, bad)

    agent = SimpleNamespace(cfg=SimpleNamespace(agents=3), spaces=Spaces(3, 5, 3, 3, shared=True))
    good = Release(
        episode=0, epoch=0, behaviours=["cooperative", "greedy", "cooperative"], topology_name="t", edges=[(0, 1), (1, 2)]
    )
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
    password = Credentials.issue(secret, RUN, "env", N).bus_password
    assert bus_credentials(password) == ("swarm", password) and password != secret.hex()
    assert Credentials.issue(secret, RUN, "agent/1", N).bus_password == password  # every process of the run may connect
    assert Credentials.issue(os.urandom(32), RUN, "env", N).bus_password != password


def test_credentials_files(tmp_path):
    creds = Credentials.issue(SECRET, RUN, "agent/2", N)
    path = creds.write(tmp_path / "agent-2.cred")
    assert oct(path.stat().st_mode & 0o777) == "0o600" and Credentials.load(path) == creds
    text = path.read_text()
    assert SECRET.hex() not in text  # the master never leaves the coordinator
    for other in ("env", "agent/1", "coordinator"):  # nor any other role's receive key
        assert Credentials.issue(SECRET, RUN, other, N).receive.hex() not in text
    with pytest.raises(SecretError, match="exists already"):
        creds.write(path)
    creds.write(path, overwrite=True)
    path.chmod(0o644)
    with pytest.raises(SecretError, match="chmod 600"):
        Credentials.load(path)
    with pytest.raises(SecretError, match="no such file"):
        Credentials.load(tmp_path / "missing")
    for bad in ("not json", "[]", '{"format": "swarm-credentials/1", "role": "agent/2"}',
                text.replace('"agents": 4', '"agents": 9')):
        p = tmp_path / "bad.cred"
        p.unlink(missing_ok=True)
        p.write_text(bad)
        p.chmod(0o600)
        with pytest.raises(SecretError, match="not a swarm credentials file"):
            Credentials.load(p)


def test_neighbours_parameters_must_fit_the_agents_networks():
    from types import SimpleNamespace

    from consensus_swarm.agent.learners import make_learner
    from consensus_swarm.agent.networks import get_params
    from consensus_swarm.config import RunConfig
    from consensus_swarm.processes.agent import AgentShell, parameter_spec
    from consensus_swarm.protocol.messages import ProtocolError
    from consensus_swarm.topologies.weights import metropolis_weights

    for schedule in ("episode", "step"):
        cfg = RunConfig(agents=3, learning={"schedule": schedule})
        learner = make_learner(cfg, metropolis_weights(3, [(0, 1), (1, 2), (0, 2)]), 0)
        shell = SimpleNamespace(spec=parameter_spec(learner, schedule, cfg.share))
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
    from consensus_swarm.protocol.messages import Join

    frame = sealer("agent/1").seal(Join(role="agent/2", pid=1), K.join)
    assert reason(lambda: sealer("coordinator").open(frame, K.join, (Join,))) == "sender"
    ok = sealer("agent/2").seal(Join(role="agent/2", pid=1), K.join)
    assert sealer("coordinator").open(ok, K.join, (Join,))[1]["from"] == "agent/2"


def sealed_body(sender: Sealer, kind: str, key: str, body: dict, reader: str) -> bytes:
    """A frame sealed with the sender's credentials around a body no honest sender would make."""
    from consensus_swarm.protocol.auth import SCHEMA_VERSION

    payload = msgpack.packb({"v": SCHEMA_VERSION, "kind": kind, "run": RUN, "from": sender.sender, "key": key, "inc": 0,
                             "seq": 10**6, "body": body}, use_bin_type=True)
    tag = tag_of(sender.credentials.send[reader], payload)
    return msgpack.packb([sender.sender, payload, {reader: tag}])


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
    receiver, agent1 = sealer("agent/2"), sealer("agent/1")
    body = params().model_dump()
    body["params"] = {"critic/0.weight": array}
    assert reason(lambda: receiver.open(sealed_body(agent1, "params", K.params(1), body, "agent/2"), K.params(1))) == "schema"


def test_the_forged_frame_helper_opens_when_its_body_is_valid():
    """(So that the schema rejections above are the arrays' doing, not the helper's.)"""
    receiver = sealer("agent/2")
    message, _ = receiver.open(
        sealed_body(sealer("agent/1"), "params", K.params(1), params().model_dump(), "agent/2"), K.params(1)
    )
    assert isinstance(message, Parameters) and message.agent == 1
    np.testing.assert_array_equal(message.params["critic/0.weight"], params().params["critic/0.weight"])
