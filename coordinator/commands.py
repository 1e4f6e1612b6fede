"""The coordinator's answers, on Zenoh's thread: commands (``swarm status``, ``inject``,
``topology apply``) and the joins of processes that ask for their place in the run.

A mixin of :class:`coordinator.swarm.SwarmRunner`: it reads and changes the runner's state
(plan, progress, members) under ``self.lock``, as the episode loop does on the main thread.
"""

from __future__ import annotations

import getpass
import os
import socket
import time

from consensus_swarm.agent import sharing
from consensus_swarm.config import Change, InlineTopology
from consensus_swarm.protocol.messages import Command, Join, Message, Reply
from consensus_swarm.topologies import TopologyError

COMMAND_WINDOW_NS = 60 * 10**9  # commands older (or newer) than this are replays (or forgeries)


def requester() -> str:
    """Who is asking, for the event log."""
    try:
        user = getpass.getuser()
    except (KeyError, OSError):
        user = str(os.getuid())
    return f"{user}@{socket.gethostname()} pid {os.getpid()}"


class CommandHandling:
    def _on_command(self, command: Message, envelope: dict) -> Reply | None:
        """Answer ``swarm status`` / ``inject`` / ``topology apply`` / ``defend`` (runs on Zenoh's thread).

        A command's sequence number is its sender's clock: one outside the window is a replay."""
        assert isinstance(command, Command) and self.bus is not None
        if abs(time.time_ns() - envelope["seq"]) > COMMAND_WINDOW_NS:
            self.bus.rejected["replay"] += 1
            return None
        try:
            data = self._status() if command.op == "status" else self._schedule(command)
            return Reply(ok=True, data=data)
        except (ValueError, TopologyError) as exc:
            return Reply(ok=False, error=str(exc))

    def _on_join(self, join: Message, envelope: dict) -> Reply:
        """Admit a process that asks for a place in the run (runs on Zenoh's thread)."""
        assert isinstance(join, Join) and self.bus is not None
        role = envelope["from"]
        if role not in self.roles:
            return Reply(ok=False, error=f"{role}: this run has env and agent/0..agent/{self.cfg.agents - 1}",
                         data={"retry": False})
        with self.lock:
            if role not in self.expecting or self.bus.is_alive(role):
                where = self.members.get(role)
                taken = f" (pid {where['pid']} on {where['host']} has it)" if where and self.bus.is_alive(role) else ""
                return Reply(ok=False, error=f"{role} is not awaited now{taken}", data={"retry": True})
            joins = self.members.get(role, {}).get("joins", 0) + 1
            self.members[role] = {"pid": join.pid, "host": join.host, "joins": joins}
            data = {"config": self.config_data, "epoch": self.epoch, "first_episode": self.join_episode}
        self.events("join", episode=self.join_episode, round=self.progress.rounds_before, process=role,
                    pid=join.pid, host=join.host, epoch=data["epoch"])
        return Reply(ok=True, data=data)

    def _note_rejections(self, e: int, counts: dict[str, dict]) -> None:
        """Log, once per change, the frames each process has dropped (forged, malformed, replayed)."""
        for role, now in counts.items():
            now = {k: v for k, v in now.items() if v}
            if now and now != self.reported.get(role):
                self.reported[role] = now
                self.events("rejected", episode=e, round=self.progress.rounds_before, process=role, frames=now)

    def _status(self) -> dict:
        with self.lock:
            p = self.progress
            return {
                "run_id": self.run_id,
                "episode": self.released,
                "completed": p.next_episode,
                "episodes": self.cfg.episodes,
                "round": p.rounds_before,
                "team_reward": p.last_team_reward,
                "epoch": self.epoch,
                "elapsed_seconds": self.elapsed(),
                "behaviours": list(self.plan.behaviours),
                "topology": {"name": self.plan.topology_name, "agents": self.cfg.agents,
                             "edges": [list(e) for e in self.plan.edges], "version": self.plan.version},
                "aggregator": self.plan.aggregator.label,
                "share": self.cfg.share,
                "agent_index": self.cfg.agent_index,
                "rollout": self.plan.rollout,
                "suspected": sorted(self.suspected),
                "isolated": list(self.plan.isolated),
                "pending": [describe(c) for c in self.plan.pending],
                "processes": {role: self._process_status(role) for role in self.roles},
                "rejected": {role: counts for role, counts in
                             {**self.reported, "coordinator": dict(self.bus.rejected) if self.bus else {}}.items() if counts},
            }

    def _process_status(self, role: str) -> dict:
        alive = self.bus.is_alive(role) if self.bus else False
        child = self.children.get(role)
        if child is not None:
            out = {"pid": child.proc.pid, "host": socket.gethostname(), "local": True,
                   "running": child.proc.poll() is None, "restarts": child.restarts, "alive_on_bus": alive}
        else:
            member = self.members.get(role, {})
            out = {"pid": member.get("pid"), "host": member.get("host"), "local": False, "running": alive,
                   "restarts": max(member.get("joins", 1) - 1, 0), "alive_on_bus": alive}
        return {**out, "phase": self._phase_of(role)}

    def _phase_of(self, role: str) -> str:
        """What ``role`` is doing in the episode being played: ``rollout``, ``training``,
        ``consensus round K`` (an agent's own word), or ``done`` once its part is in."""
        e = self.released
        if e < self.progress.next_episode:
            return "between episodes"
        if role == "env":
            return "done" if self.env_done == e else ("rollout" if self.plan.rollout == "environment" else "lockstep")
        phase = self.phases.get(int(role.split("/")[1]))
        if phase is None or phase.episode != e or phase.epoch != self.epoch:
            return "waiting"
        if self.cfg.learning.schedule == "step" and phase.phase != "done":
            return "lockstep (a consensus round per step)"
        return f"consensus round {phase.round}" if phase.phase == "consensus" else phase.phase

    def _schedule(self, command: Command) -> dict:
        cfg = self.cfg
        with self.lock:
            earliest = self.released + 1  # changes never reach into an episode already released
            at = earliest if command.at_episode is None else command.at_episode
            if at < earliest:
                raise ValueError(f"--at-episode {at}: episode {at} has already started; the earliest is {earliest}")
            if command.at_episode is None and at >= cfg.episodes:  # a control sent as the run ends
                raise ValueError(f"the run is ending: its last episode ({cfg.episodes - 1}) has started, so no episode "
                                 "is left to change")
            if at >= cfg.episodes:
                raise ValueError(f"--at-episode {at}: the run has episodes 0..{cfg.episodes - 1}")
            if command.op == "inject":
                if command.agent is None or not 0 <= command.agent < cfg.agents:
                    raise ValueError(f"--agent {command.agent}: ids are 0..{cfg.agents - 1}")
                change = Change(episode=at, agent=command.agent, behaviour=command.behaviour)
                if change.behaviour == "silent" and cfg.round_timeout is None:
                    raise ValueError("--behaviour silent: this run has no round_timeout, so the silent agent's "
                                     "neighbours would wait for it until --timeout and stop the run")
            elif command.op == "defend":
                change = Change(episode=at, aggregator=command.aggregator, trim=command.trim, clip=command.clip)
            elif command.op == "rollout":
                if command.rollout == "lockstep" and cfg.batched():
                    raise ValueError(f"--mode lockstep: this run's {cfg.learner} learner plays whole rounds of its batched "
                                     "worlds in the environment; lockstep rollouts are the paper learner's")
                if command.rollout == "environment" and cfg.learning.schedule == "step":
                    raise ValueError("--mode environment: this run learns on the step schedule, whose actor changes at "
                                     "every step; it needs lockstep rollouts")
                change = Change(episode=at, rollout=command.rollout)
            else:
                change = Change(episode=at, topology=InlineTopology(
                    name=command.topology_name or "applied", agents=cfg.agents, edges=[list(e) for e in command.edges]))
            change = self.plan.schedule(change, cfg.agents)
            self.save_checkpoint()
            # The episode's first consensus round: a fixed number of rounds per episode on the episode
            # schedule (two with the paper's sharing); on the step schedule it depends on episode
            # lengths to come (the event log has it).
            per_episode = len(sharing.rounds(cfg.share, "episode"))
            round_ = per_episode * at if cfg.learning.schedule == "episode" else None
            self.events(command.op, episode=at, round=round_, change=describe(change), who=command.requester)
            return {"episode": at, "round": round_, "change": describe(change)}


def describe(change: Change) -> dict:
    """A change as the event log and ``swarm status`` show it."""
    if change.aggregator is not None:
        return {
            k: v for k, v in (("aggregator", change.aggregator), ("trim", change.trim), ("clip", change.clip)) if v is not None
        }
    if change.isolate is not None:
        return {"isolate": change.isolate}
    if change.rollout is not None:
        return {"rollout": change.rollout}
    if change.topology is None:
        return {"agent": change.agent, "behaviour": change.behaviour}
    topo = change.topology
    assert isinstance(topo, InlineTopology)
    return {"topology": topo.name, "edges": topo.edges}
