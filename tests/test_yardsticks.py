"""The facts the scripted oracles of benchmarks/ rely on, checked against the worlds themselves
(the figures the benchmarks print are measured, never asserted)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))


def test_the_speaker_listener_oracle_reads_and_moves_as_its_docstring_says():
    """vmas:simple_speaker_listener: the speaker's message is its action % 3 and reaches the
    listener's last 3 observed values one step later as a one-hot; the listener's action
    3 * ix + iy pushes +x for ix = 2 and -y for iy = 1; the goal is the speaker's largest colour
    channel, and every agent's reward is -2 x the listener's distance to it."""
    pytest.importorskip("vmas")
    import torch
    import vmas
    import yardsticks_sl as y

    env = vmas.make_env("simple_speaker_listener", num_envs=4, device="cpu", continuous_actions=False, seed=3,
                        max_steps=y.STEPS)
    speaker, listener = (o.numpy() for o in env.reset(seed=3))
    assert speaker.shape == (4, 3) and listener.shape == (4, 11)
    assert not listener[:, 8:11].any()  # no message before the first step
    message = np.array([0, 1, 2, 1])
    move = np.array([3 * 2 + 1] * 4)  # +x, -y
    obs, rewards, _, _ = env.step([torch.as_tensor(9 * 1 + message), torch.as_tensor(move)])
    speaker, listener = (o.numpy() for o in obs)
    np.testing.assert_array_equal(listener[:, 8:11].argmax(axis=1), message)
    assert (listener[:, 0] > 0).all() and (listener[:, 1] < 0).all()  # its velocity: +x, -y
    goal = speaker.argmax(axis=1)
    world = env.scenario.world
    listener_pos = world.agents[1].state.pos.numpy()
    landmarks = np.stack([lm.state.pos.numpy() for lm in world.landmarks], axis=1)
    distance = np.linalg.norm(landmarks[np.arange(4), goal] - listener_pos, axis=1)
    for r in rewards:
        np.testing.assert_allclose(r.numpy(), -2 * distance, rtol=1e-5)
    assert y.axis_choice(np.array([[1.0, -1.0], [0.0, 0.0], [-1.0, 1.0]]), 0.3).tolist() == [7, 0, 5]


def test_the_speaker_listener_oracle_beats_guessing_and_random():
    """On a few episodes (the benchmark's own seeds): oracle above guess above random."""
    pytest.importorskip("vmas")
    import yardsticks_sl as y

    r = {p: y.episode_returns(p, 50, seed=1).mean() for p in ("random", "guess", "oracle")}
    assert r["oracle"] > r["guess"] > r["random"], r


def test_the_speaker_listener_yardsticks_on_mpe2_read_and_move_as_their_docstring_says():
    """mpe:simple_speaker_listener: the listener's Discrete(5) action is the nearest of mpe2's five
    forces (no force, -x, +x, -y, +y) to the PD rule's, and on a few episodes the oracle beats the
    deaf listener heading for the centre, which beats random."""
    pytest.importorskip("mpe2")
    import yardsticks_sl as y

    still, right, down = np.zeros((1, 11)), np.zeros((1, 11)), np.zeros((1, 11))
    right[0, 2:8] = [1.0, 0.1] * 3  # every landmark to its right
    down[0, 2:8] = [0.1, -1.0] * 3
    assert [int(y.steer_mpe(o, None, y.MPE_GAINS)[0]) for o in (still, right, down)] == [0, 2, 3]
    r = {p: y.episode_returns(p, 40, seed=1, world="mpe:simple_speaker_listener").mean()
         for p in ("random", "centre", "oracle")}
    assert r["oracle"] > r["centre"] > r["random"], r
