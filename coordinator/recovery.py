"""Recovery: what the swarm runner does when one of its processes dies or freezes.

A child lost before the first episode is released is started again; one lost mid-run is killed
(if frozen), everyone else is rewound to the checkpoint at the start of the interrupted episode,
it is restarted from its own and the episode is replayed. A process lost while that goes on is
recovered within the same replay. More than :data:`MAX_RECOVERIES` faults at one episode (a
crash loop) end the run.
"""

from __future__ import annotations

import subprocess

from consensus_swarm.coordinator.children import ChildLost, SwarmError
from consensus_swarm.protocol.bus import Bus, BusTimeout, RunStopped
from consensus_swarm.protocol.messages import Control, Release
from consensus_swarm.runtime import roles

MAX_RECOVERIES = 10  # faults at one episode before the run gives up; faults spread over a run are not limited


class Recovery:
    """The recovery steps of :class:`coordinator.swarm.SwarmRunner` (a mixin: it uses the runner's
    children, bus, epoch, events and hello handshake)."""

    def _lost(self, role: str) -> ChildLost:
        """Why ``role`` left the bus: its exit if it has died (given a moment), else a freeze.
        Raises :class:`SwarmError` for a child that exited with an error of its own."""
        if role not in self.children:
            who = self.members.get(role, {})
            return ChildLost(role, f"{roles.describe(role)} (pid {who.get('pid')} on {who.get('host')}) left the bus")
        child = self.children[role]
        try:
            code = child.proc.wait(timeout=0.5)
        except subprocess.TimeoutExpired:
            code = None
        if code is not None and code > 0:  # it failed on its own (see its log): a restart would too
            raise SwarmError(child.describe_exit())
        if code is not None:
            return ChildLost(role, child.describe_exit())
        return ChildLost(role, f"{roles.describe(role)} (pid {child.proc.pid}) stopped answering "
                               f"(no liveliness for {self.cfg.liveness:g} s); killed it")

    def _raise_if_child_lost(self) -> None:
        try:
            self.check_children()
        except ChildLost as lost:
            raise SwarmError(str(lost)) from None

    def _count_fault(self, lost: ChildLost, episode: int) -> None:
        """Log the fault and count it as a recovery; give up past MAX_RECOVERIES faults at one
        episode (a process that fails every time it replays it)."""
        self.recoveries += 1
        self.faults_at[episode] = self.faults_at.get(episode, 0) + 1
        self.events("fault", episode=episode, round=self.progress.rounds_before, process=lost.role, reason=str(lost))
        if self.faults_at[episode] > MAX_RECOVERIES:
            raise SwarmError(f"{lost} — giving up after {MAX_RECOVERIES} recoveries at episode {episode}")

    def _restart_before_start(self, bus: Bus, lost: ChildLost) -> None:
        """A child killed before the first episode is released: nothing to rewind, start it again."""
        e = self.first_episode
        self._count_fault(lost, e)
        self.children[lost.role].proc.wait()
        bus.wait_gone(lost.role, self.cfg.liveness * 3 + 5)
        self._spawn(lost.role)
        self.events("recovery", episode=e, round=self.progress.rounds_before, process=lost.role,
                    pid=self.children[lost.role].proc.pid, epoch=self.epoch, replayed_episode=None)

    def _recover(self, bus: Bus, lost: ChildLost, release: Release) -> None:
        """Kill the lost child, rewind everyone to the start of the episode, restart it, rejoin.

        A process lost while this goes on (the restarted one again, or another) is recovered in the
        same way, within the same replay: every local child restarted so far is started again after
        the newest rewind, so that each joins in the epoch the others are in."""
        e = release.episode
        restarted: list[str] = []
        while True:
            self._count_fault(lost, e)
            if lost.role not in restarted:
                restarted.append(lost.role)
            for role in restarted:
                child = self.children.get(role)
                if child is not None:
                    if child.proc.poll() is None:
                        child.proc.kill()
                    child.proc.wait()
                bus.unwatch(role)
                if child is not None or role == lost.role:
                    bus.wait_gone(role, self.cfg.liveness * 3 + 5)
            with self.lock:
                self.epoch += 1
                bus.epoch = self.epoch
                self.join_episode = e
            bus.send(bus.keys.control, Control(command="rewind", episode=e, epoch=self.epoch, restarted=lost.role))
            for role in restarted:
                if role in self.children:
                    self._spawn(role)
            try:
                self._await_hellos(bus, restarted)
                break
            except ChildLost as again:  # lost again, or another one, while it recovered: once more
                lost = again
            except RunStopped as again:
                if again.role in self.roles and not again.failed and self.access.embedded:
                    lost = self._lost(again.role)
                    continue
                hint = f"; see {self.out / 'logs'}" if again.failed else ""
                if again.role in self.roles and not again.failed and not self.access.embedded:
                    hint = f" (two processes left the bus together: is the router at {self.hub} still up?)"
                raise SwarmError(f"recovery from '{lost}' failed: {again}{hint}") from None
            except (BusTimeout, SwarmError) as again:
                raise SwarmError(f"recovery from '{lost}' failed: {again}") from None
        for role in restarted:
            bus.watch(role)
            self.events("recovery", episode=e, round=self.progress.rounds_before, process=role,
                        pid=self._process_status(role)["pid"], epoch=self.epoch, replayed_episode=e)
