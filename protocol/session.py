"""Zenoh sessions of the swarm: explicit endpoints, no scouting, capped messages, optional user/password.

:func:`zenoh_config` builds every session's configuration (from a deployment's JSON5 file, if
given), :func:`open_session` opens one, :func:`refuse_placeholder_passwords` refuses the
shipped ``CHANGE-ME`` passwords before any session opens, and :func:`ask` sends one sealed query
on a short-lived session (joining a run, the operator's commands).
"""

from __future__ import annotations

import json
import logging
import os
import socket
import tempfile
from collections.abc import Iterable
from pathlib import Path

import zenoh

from consensus_swarm.protocol.auth import MAX_FRAME, Sealer
from consensus_swarm.protocol.messages import Message, ProtocolError, Reply

log = logging.getLogger("swarm.bus")

PLACEHOLDER = "CHANGE-ME"


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def refuse_placeholder_passwords(cfg: zenoh.Config, base: Path) -> None:
    """The shipped configs (deploy/zenoh) hold placeholder passwords: a deployment that forgot to
    set its own would accept anyone who read this repository. Refuse it before any session opens."""
    try:
        usrpwd = json.loads(cfg.get_json("transport/auth/usrpwd")) or {}
    except (zenoh.ZError, ValueError):
        return
    if PLACEHOLDER in str(usrpwd.get("password") or ""):
        raise ValueError(f"--zenoh-config {base}: transport/auth/usrpwd/password is the shipped placeholder "
                         f"({PLACEHOLDER}...); set a password of your own (deploy/README.md)")
    dictionary = usrpwd.get("dictionary_file")
    if dictionary:
        path = Path(dictionary) if Path(dictionary).is_absolute() else Path.cwd() / dictionary
        try:
            text = path.read_text()
        except OSError:
            return  # Zenoh names a missing dictionary itself
        if PLACEHOLDER in text:
            raise ValueError(f"--zenoh-config {base}: the password dictionary {dictionary} holds the shipped "
                             f"placeholder ({PLACEHOLDER}...); set passwords of your own (deploy/README.md)")


def _configured_user(cfg: zenoh.Config) -> bool:
    try:
        return bool((json.loads(cfg.get_json("transport/auth/usrpwd")) or {}).get("user"))
    except (zenoh.ZError, ValueError):
        return False


def zenoh_config(
    *, listen: Iterable[str] | None, connect: Iterable[str], lease: float | None = None, mode: str = "peer",
    base: Path | None = None, credentials: tuple[str, str] | None = None, dictionary: Path | None = None,
    role_login: tuple[str, str] | None = None,
) -> zenoh.Config:
    """A session with explicit endpoints and multicast scouting off, so runs never see each other.

    ``lease`` (seconds) bounds how long a frozen peer keeps its links, and so its liveliness token.
    ``mode="client"`` makes a session that talks through the hub or router alone (no mesh links).
    ``base`` is a Zenoh JSON5 config file to start from (TLS certificates, user/password: see
    ``deploy/zenoh``); mode, endpoints, scouting and shared memory are set on top of it.
    ``role_login`` (user, password): the role's own Zenoh user at a router with per-role access
    control (:mod:`protocol.acl`), used when ``base`` is given and names no user of its own.
    ``credentials`` (user, password) authenticate this session to its peers; with ``dictionary``,
    a file of ``user:password`` lines, it also refuses peers that do not present them.
    """
    try:
        cfg = zenoh.Config.from_file(str(base)) if base is not None else zenoh.Config()
    except zenoh.ZError as exc:
        raise ValueError(f"--zenoh-config {base}: {str(exc).splitlines()[0]}") from None
    if base is not None:
        refuse_placeholder_passwords(cfg, base)
    cfg.insert_json5("mode", json.dumps(mode))
    if mode == "client":
        cfg.insert_json5("connect/timeout_ms", "5000")
    if listen is not None:  # None: the endpoints of ``base``
        cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    # A child up before the hub listens tries again after 0.1 s (Zenoh's default: 1 s, then 2, 4).
    cfg.insert_json5("connect/retry", json.dumps({"period_init_ms": 100, "period_max_ms": 1000,
                                                  "period_increase_factor": 2}))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    # Shared memory would map a 16 MiB segment of every peer into every process (N^2 memory);
    # the swarm's messages are small, loopback TCP carries them well.
    cfg.insert_json5("transport/shared_memory/enabled", "false")
    # Zenoh would reassemble a fragmented message of up to 1 GiB before our size check saw it.
    cfg.insert_json5("transport/link/rx/max_message_size", str(MAX_FRAME + 64 * 1024))
    if lease is not None:
        cfg.insert_json5("transport/link/tx/lease", str(int(lease * 1000)))
        cfg.insert_json5("transport/link/tx/keep_alive", "4")
    if mode == "peer":
        # Only one of two peers that gossip tells about each other opens their link: peers with
        # user/password that connect to each other at once can fail to link at all (zenoh #2577).
        cfg.insert_json5("scouting/gossip/autoconnect_strategy",
                         json.dumps({"peer": {"to_router": "always", "to_peer": "greater-zid"}}))
    if credentials is None and role_login is not None and base is not None and not _configured_user(cfg):
        credentials = role_login
    if credentials is not None:
        cfg.insert_json5("transport/auth/usrpwd/user", json.dumps(credentials[0]))
        cfg.insert_json5("transport/auth/usrpwd/password", json.dumps(credentials[1]))
    if dictionary is not None:
        cfg.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(dictionary)))
    return cfg


def open_session(
    *, listen: Iterable[str], connect: Iterable[str], lease: float | None = None, mode: str = "peer",
    base: Path | None = None, credentials: tuple[str, str] | None = None, role_login: tuple[str, str] | None = None,
) -> zenoh.Session:
    """Open a session (see :func:`zenoh_config`). A session that listens and has ``credentials``
    also demands them of whoever connects to it: Zenoh reads them from a dictionary file, which
    lives (mode 0600) only while the session opens."""
    listen = list(listen)
    if credentials is None or not listen:
        return zenoh.open(zenoh_config(listen=listen, connect=connect, lease=lease, mode=mode, base=base,
                                       credentials=credentials, role_login=role_login))
    fd, name = tempfile.mkstemp(prefix="swarm-bus-", suffix=".users")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(f"{credentials[0]}:{credentials[1]}\n")
        return zenoh.open(zenoh_config(listen=listen, connect=connect, lease=lease, mode=mode, base=base,
                                       credentials=credentials, dictionary=Path(name)))
    finally:
        os.unlink(name)


def ask(session: zenoh.Session, sealer: Sealer, key_expr: str, message: Message, timeout: float) -> Reply | None:
    """Send one sealed query; return the first authentic reply of the coordinator to it. Replies
    that are not the coordinator's, sealed for this process, or answer another query, are skipped."""
    frame, seq = sealer.seal_numbered(message, key_expr)
    for reply in session.get(key_expr, payload=frame, timeout=timeout):
        if reply.ok is None:
            continue
        try:
            answer, _ = sealer.open(reply.ok.payload.to_bytes(), key_expr, (Reply,), replay_check=False, owner="coordinator")
        except ProtocolError as exc:
            log.warning("%s: dropped a reply on %s (%s)", sealer.sender, key_expr, exc)
            continue
        assert isinstance(answer, Reply)
        if answer.answer_to == seq:
            return answer
    return None
