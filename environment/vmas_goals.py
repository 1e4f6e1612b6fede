"""VMAS's ``simple_speaker_listener`` with a goal of its own in every copy (``vmas:simple_speaker_listener``).

VMAS's port of the MPE scenario draws the goal landmark once per reset of the whole batch
(``torch.randint(0, 3, (1,)).item()`` in ``reset_world_at``, and none when one copy is reset), so
every copy of a round has the same goal: the speaker sees the same colour in all of them. For a
learner that updates on a round of B copies this is one goal per update, not B independent
episodes: the listener's every update pulls it towards that round's landmark whatever was said, and
no round holds two goals whose words could be told apart. MPE's scenario (and mpe2's) draws the goal
per episode, that is, per copy here.

:class:`SpeakerListener` is VMAS's scenario with the goal drawn per copy (``goal``, (B,) landmark
indices, from torch's generator, which VMAS seeds and keeps for itself): the speaker observes its
copy's goal colour, both agents are rewarded -2 x the listener's distance to its copy's goal (VMAS's
reward, which adds that distance once per agent), the goal is drawn again where a copy is reset
alone. Everything else (the landmarks' colours, the starts, the listener's observation, the
actions) is VMAS's own. ``env_options`` ``{"shared_goal": true}`` gives VMAS's behaviour back (one
goal for every copy), for comparison.
"""

from __future__ import annotations

import torch
from vmas.scenarios.mpe.simple_speaker_listener import Scenario as VmasSpeakerListener

SCENARIOS = ("simple_speaker_listener",)  # the VMAS scenarios this module replaces (environment/vmas.py)


class SpeakerListener(VmasSpeakerListener):
    """VMAS's simple_speaker_listener, its goal drawn per copy (module docstring)."""

    def make_world(self, batch_dim: int, device: torch.device, **kwargs):
        self.shared_goal = bool(kwargs.pop("shared_goal", False))
        self.goal = torch.zeros(batch_dim, dtype=torch.long, device=device)
        return super().make_world(batch_dim, device, **kwargs)

    def reset_world_at(self, env_index: int | None = None):
        super().reset_world_at(env_index)
        if self.shared_goal:
            self.goal[:] = self.world.landmarks.index(self.world.agents[0].goal_b)
            return
        n = len(self.world.landmarks)
        if env_index is None:
            self.goal = torch.randint(0, n, (self.world.batch_dim,), device=self.world.device)
        else:
            self.goal[env_index] = torch.randint(0, n, (1,), device=self.world.device)[0]

    def goal_positions(self) -> torch.Tensor:
        """(B, 2): each copy's goal landmark's position."""
        marks = torch.stack([lm.state.pos for lm in self.world.landmarks], dim=1)  # (B, L, 2)
        return marks[torch.arange(self.world.batch_dim, device=self.world.device), self.goal]

    def listener(self):
        return self.world.agents[0].goal_a  # (VMAS's: the speaker's goal_a is the listener)

    def goal_distance(self) -> torch.Tensor:
        """(B,): the listener's distance to its copy's goal (VMAS's formula, in float32)."""
        return torch.sqrt(torch.sum(torch.square(self.listener().state.pos - self.goal_positions()), dim=-1))

    def reward(self, agent):
        if agent == self.world.agents[0]:  # (VMAS's sum: the distance once per agent, in float32)
            self.rew = torch.zeros(self.world.batch_dim, device=self.world.device)
            for _ in self.world.agents:
                self.rew += -self.goal_distance()
        return self.rew

    def observation(self, agent):
        if not agent.movable:  # the speaker: its copy's goal colour
            colours = torch.stack([lm.color for lm in self.world.landmarks])  # (L, 3)
            return colours[self.goal]
        return super().observation(agent)
