"""agent.optim.Adam gives torch.optim.Adam's parameters bit for bit, and checkpoints round-trip."""

from __future__ import annotations

import pytest
import torch

from consensus_swarm.agent.networks import mlp
from consensus_swarm.agent.optim import Adam


def fit(net, opt, x, y, steps):
    for _ in range(steps):
        opt.zero_grad()
        ((net(x) - y) ** 2).mean().backward()
        opt.step()


@pytest.mark.parametrize("lr", [0.001, 0.01])
def test_bit_identical_to_torch_adam(lr):
    ours, theirs = (mlp(5, 30, 3, torch.Generator().manual_seed(7)) for _ in range(2))
    x, y = torch.randn(64, 5, generator=torch.Generator().manual_seed(1)), torch.randn(64, 3)
    fit(ours, Adam(ours.parameters(), lr=lr), x, y, 250)
    fit(theirs, torch.optim.Adam(theirs.parameters(), lr=lr), x, y, 250)
    for p, q in zip(ours.parameters(), theirs.parameters(), strict=True):
        assert torch.equal(p, q)


def test_state_dict_round_trip_continues_identically():
    x, y = torch.randn(32, 5), torch.randn(32, 1)
    a = mlp(5, 30, 1, torch.Generator().manual_seed(3))
    opt_a = Adam(a.parameters(), lr=0.01)
    fit(a, opt_a, x, y, 20)
    b = mlp(5, 30, 1, torch.Generator().manual_seed(99))
    b.load_state_dict(a.state_dict())
    opt_b = Adam(b.parameters(), lr=0.01)
    opt_b.load_state_dict(opt_a.state_dict())
    fit(a, opt_a, x, y, 20)
    fit(b, opt_b, x, y, 20)
    for p, q in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.equal(p, q)
