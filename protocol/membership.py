"""A process's membership of a run: asking the coordinator for a place (``join``), saying hello,
and playing the episodes the coordinator releases, rewinding when it says so.

Every role but the coordinator runs :func:`take_part`; the coordinator answers on the ``join``
queryable (:mod:`coordinator.commands`).
"""

from __future__ import annotations

import logging
import os
import socket
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import zenoh

from consensus_swarm.protocol.auth import Sealer
from consensus_swarm.protocol.bus import Bus, BusAccess, BusTimeout, Rewind, RunStopped
from consensus_swarm.protocol.keys import Keys
from consensus_swarm.protocol.messages import Control, Failure, Hello, Join, Release
from consensus_swarm.protocol.session import ask
from consensus_swarm.runtime import watchdog
from consensus_swarm.runtime.errors import first_line
from consensus_swarm.runtime.waits import Deadline

log = logging.getLogger("swarm.bus")


class JoinRefused(RuntimeError):
    """The coordinator will not have this process in the run (the reason is one line)."""


@dataclass(frozen=True)
class Admission:
    """The coordinator's answer to a process that joins: the run's configuration (a mapping),
    the epoch to start in and the episode whose checkpoint to start from."""

    config: dict
    epoch: int
    first_episode: int


def one_line(exc: BaseException, limit: int = 300) -> str:
    """``TypeName: first line of the message``, at most ``limit`` characters."""
    return f"{type(exc).__name__}: {first_line(exc, limit)}"[:limit]


def request_join(access: BusAccess, role: str, timeout: float, interval: float = 0.5) -> Admission:
    """Ask the run's coordinator for a place as ``role``; wait for it (and for the router or
    hub) up to ``timeout`` seconds, so processes may start in any order."""
    sealer = Sealer(access.credentials, incarnation=time.time_ns())
    keys, deadline = Keys(access.run_id), Deadline(timeout)
    why, told = f"no router or hub answers at {access.endpoint}", 0.0
    while not deadline.expired:
        try:
            session = access.client()
        except zenoh.ZError as exc:
            why = f"cannot reach {access.endpoint} ({str(exc).splitlines()[0]})"
            deadline.sleep(interval)
            continue
        with session:
            why = (f"no coordinator of run {access.run_id} answers at {access.endpoint} "
                   "(is it started, with this --run, and were these credentials issued for it?)")
            while not deadline.expired:
                reply = ask(session, sealer, keys.join, Join(role=role, pid=os.getpid(), host=socket.gethostname()),
                            min(2.0, max(deadline.remaining, 0.1)))
                if reply is not None and reply.ok:
                    d = reply.data
                    return Admission(d["config"], int(d["epoch"]), int(d["first_episode"]))
                if reply is not None:
                    if not reply.data.get("retry"):
                        raise JoinRefused(reply.error)
                    why = reply.error
                if time.monotonic() - told > 10:
                    log.info("%s: waiting to join run %s: %s", role, access.run_id, why)
                    told = time.monotonic()
                deadline.sleep(interval)
    raise BusTimeout(f"{role}: could not join run {access.run_id} within {timeout:g} s: {why}")


def take_part(access: BusAccess, role: str, join_timeout: float, parse: Callable[[dict], object],
              play: Callable[[Bus, object, int], None]) -> None:
    """A child's whole life: join the run, open its bus with the run's settings, play its part.

    ``parse`` turns the configuration the coordinator sent into the run's settings (the
    ``RunConfig``, with its ``liveness``); ``play(bus, cfg, first_episode)`` builds the role's
    shell and runs it."""
    admission = request_join(access, role, join_timeout)
    cfg = parse(admission.config)
    if getattr(cfg, "agents", access.credentials.agents) != access.credentials.agents:
        raise JoinRefused(f"{role}: the credentials were issued for a run of {access.credentials.agents} agents, "
                          f"run {access.run_id} has {cfg.agents}; issue them again (swarm credentials issue --agents "
                          f"{cfg.agents})")
    watchdog.install_test_hang()
    watchdog.start(getattr(cfg, "hang_timeout", 60.0), role)
    with access.bus(lease=cfg.liveness, epoch=admission.epoch) as bus:
        try:
            play(bus, cfg, admission.first_episode)
        except (RunStopped, Rewind, KeyboardInterrupt):
            raise
        except Exception as exc:  # tell the coordinator why, in one line, before the log's traceback
            try:
                bus.send(bus.keys.failure, Failure(role=role, error=one_line(exc)))
            except Exception:  # noqa: BLE001 - the bus itself may be what failed
                pass
            raise


def join_run(bus: Bus, peers: Iterable[str], hello: Callable[[], Hello], timeout: float) -> None:
    """A child's start-up handshake, after it has subscribed to everything it needs.

    Announce liveliness, wait until every peer it publishes to is visible (so its messages have a
    route), and say hello to the coordinator. From then on the coordinator's disappearance stops
    the process.
    """
    bus.announce()
    bus.wait_alive({"coordinator", *peers}, timeout)
    bus.watch("coordinator")
    bus.send(bus.keys.hello, hello())
    log.info("%s: joined run %s in epoch %d", bus.role, bus.keys.run_id, bus.epoch)


def episode_loop(
    bus: Bus,
    first: int,
    episodes: int,
    play: Callable[[Release], None],
    restore: Callable[[int], None],
    hello: Callable[[], Hello],
    timeout: float,
) -> None:
    """Play episodes ``first``..``episodes-1``, each once the coordinator releases it.

    On a rewind the process restores its checkpoint of the episode named, waits until the
    restarted peer is visible, says hello in the new epoch and goes on from there; a newer rewind
    while it waits (the restarted peer lost again) takes its place.
    """
    e = first
    rewind: Rewind | None = None
    while True:
        try:
            if rewind is not None:  # (a newer rewind while this one waits replaces it)
                r, rewind = rewind, None
                log.info("%s: %s", bus.role, r)
                bus.epoch = r.epoch
                restore(r.episode)
                if r.restarted and r.restarted != bus.role:
                    bus.wait_alive([r.restarted], timeout, incarnation=r.epoch, interruptible=True)
                bus.send(bus.keys.hello, hello())
                e = r.episode
                continue
            if e >= episodes:
                bus.take(lambda m: isinstance(m, Control) and m.command == "finish", timeout, "the coordinator's finish")
                log.info("%s: finished", bus.role)
                return
            release = bus.take(
                lambda m: isinstance(m, Release) and m.episode == e, timeout, f"the coordinator's release of episode {e}"
            )
            play(release)
            e += 1
        except Rewind as r:
            rewind = r
