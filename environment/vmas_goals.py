"""VMAS's goal scenarios with a goal of their own in every copy (``vmas:simple_speaker_listener``,
``vmas:simple_reference``).

VMAS's ports of these MPE scenarios draw each goal landmark once per reset of the whole batch
(``torch.randint(0, 3, (1,)).item()`` in ``reset_world_at``, and none when one copy is reset), so
every copy of a round has the same goals: an agent that sees a goal's colour sees the same one in
all of them. For a learner that updates on a round of B copies this is one goal per update, not B
independent episodes: the listener's every update pulls it towards that round's landmark whatever
was said, and no round holds two goals whose words could be told apart. MPE's scenarios (and
mpe2's) draw the goals per episode, that is, per copy here.

:class:`SpeakerListener` and :class:`Reference` are VMAS's scenarios with every goal drawn per copy
(``goals``: (holders, B) landmark indices, from torch's generator, which VMAS seeds and keeps for
itself), observed and rewarded as VMAS observes and rewards the batch's one goal: the goal's colour
in the observation of the agent that holds it, minus the distance of the goal's agent to its copy's
goal landmark in everyone's reward (VMAS's sums, in float32). A copy reset alone draws its goals
again. Everything else (the landmarks' colours, the starts, the other observations, the actions)
is VMAS's own. ``env_options`` ``{"shared_goal": true}`` gives VMAS's behaviour back (one goal for
every copy), to the bit, for comparison.
"""

from __future__ import annotations

import torch
from vmas.scenarios.mpe.simple_reference import Scenario as VmasReference
from vmas.scenarios.mpe.simple_speaker_listener import Scenario as VmasSpeakerListener


class _GoalPerCopy:
    """What both scenarios add to VMAS's: each goal holder's goal landmark per copy."""

    holders: tuple[int, ...]  # the agents that hold a goal (VMAS's goal_b), in order

    def make_world(self, batch_dim: int, device: torch.device, **kwargs):
        self.shared_goal = bool(kwargs.pop("shared_goal", False))
        self.goals = torch.zeros((len(self.holders), batch_dim), dtype=torch.long, device=device)
        return super().make_world(batch_dim, device, **kwargs)

    def reset_world_at(self, env_index: int | None = None):
        super().reset_world_at(env_index)
        world = self.world
        if self.shared_goal:
            for k, i in enumerate(self.holders):
                self.goals[k] = world.landmarks.index(world.agents[i].goal_b)
        elif env_index is None:
            self.goals = torch.randint(0, len(world.landmarks), (len(self.holders), world.batch_dim), device=world.device)
        else:
            self.goals[:, env_index] = torch.randint(0, len(world.landmarks), (len(self.holders),), device=world.device)

    def _marks(self) -> torch.Tensor:
        return torch.stack([lm.state.pos for lm in self.world.landmarks], dim=1)  # (B, L, 2)

    def goal_colours(self, k: int) -> torch.Tensor:
        """(B, 3): the colour of goal holder ``k``'s goal landmark in every copy."""
        return torch.stack([lm.color for lm in self.world.landmarks])[self.goals[k]]

    def goal_gaps(self) -> list[torch.Tensor]:
        """Per goal holder, (B, 2): its goal's agent's position minus its copy's goal landmark's."""
        marks, rows = self._marks(), torch.arange(self.world.batch_dim, device=self.world.device)
        return [self.world.agents[i].goal_a.state.pos - marks[rows, self.goals[k]] for k, i in enumerate(self.holders)]


def _distance(gap: torch.Tensor) -> torch.Tensor:
    return torch.sqrt(torch.sum(torch.square(gap), dim=-1))


class SpeakerListener(_GoalPerCopy, VmasSpeakerListener):
    """VMAS's simple_speaker_listener, its goal drawn per copy: the speaker (agent 0) holds it."""

    holders = (0,)

    def reward(self, agent):
        if agent == self.world.agents[0]:  # (VMAS's: the listener's distance, once per agent)
            self.rew = torch.zeros(self.world.batch_dim, device=self.world.device)
            distance = _distance(self.goal_gaps()[0])
            for _ in self.world.agents:
                self.rew += -distance
        return self.rew

    def observation(self, agent):
        if not agent.movable:  # the speaker: its copy's goal colour
            return self.goal_colours(0)
        return super().observation(agent)


class Reference(_GoalPerCopy, VmasReference):
    """VMAS's simple_reference, its two goals drawn per copy: each agent holds one, for the other."""

    holders = (0, 1)

    def reward(self, agent):
        if agent == self.world.agents[0]:  # (VMAS's: both goals' distances)
            self.rew = torch.zeros(self.world.batch_dim, device=self.world.device)
            for gap in self.goal_gaps():
                self.rew += -_distance(gap)
        return self.rew

    def observation(self, agent):
        k = self.world.agents.index(agent)
        marks = [lm.state.pos - agent.state.pos for lm in self.world.landmarks]
        comm = [other.state.c for other in self.world.agents if other is not agent]
        return torch.cat([agent.state.vel, *marks, self.goal_colours(k), *comm], dim=-1)


SCENARIOS = {"simple_speaker_listener": SpeakerListener, "simple_reference": Reference}  # (environment/vmas.py)
