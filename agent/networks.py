"""The three networks of every agent (docs/algorithm.md, "Learner"): actor, critic and reward network.

All are Dense(30, ReLU, He-normal) -> Dense(30, ReLU, He-normal) -> output, like the Keras
reference code: He-normal is Keras' truncated normal with std sqrt(2 / fan_in) (corrected for
the truncation at two standard deviations), output layers use Keras' default Glorot-uniform,
biases start at zero.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

# Keras' VarianceScaling divides by this so the truncated normal keeps the requested variance.
_TRUNCATION_CORRECTION = 0.87962566103423978


def he_normal_(weight: torch.Tensor, generator: torch.Generator) -> None:
    fan_in = weight.shape[1]
    std = math.sqrt(2.0 / fan_in) / _TRUNCATION_CORRECTION
    nn.init.trunc_normal_(weight, 0.0, std, -2.0 * std, 2.0 * std, generator=generator)


def mlp(in_dim: int, hidden: int, out_dim: int, generator: torch.Generator) -> nn.Sequential:
    """Input -> Dense(hidden, ReLU) -> Dense(hidden, ReLU) -> Dense(out_dim), linear output."""
    net = nn.Sequential(
        nn.Linear(in_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, out_dim)
    )
    with torch.no_grad():
        he_normal_(net[0].weight, generator)
        he_normal_(net[2].weight, generator)
        nn.init.xavier_uniform_(net[4].weight, generator=generator)
        for layer in (net[0], net[2], net[4]):
            layer.bias.zero_()
    return net


def get_params(net: nn.Module) -> dict[str, np.ndarray]:
    """The network's tensors as float32 arrays, in ``state_dict`` order (the same on every agent)."""
    return {name: t.detach().numpy().astype(np.float32, copy=True) for name, t in net.state_dict().items()}


def set_params(net: nn.Module, params: dict[str, np.ndarray]) -> None:
    """Load tensors produced by :func:`get_params` (or a consensus of them) into ``net``."""
    state = net.state_dict()
    if list(params) != list(state):
        raise ValueError(f"parameter names differ: got {list(params)}, expected {list(state)}")
    with torch.no_grad():
        for name, t in state.items():
            value = params[name]
            if value.shape != tuple(t.shape):
                raise ValueError(f"parameter {name}: shape {value.shape}, expected {tuple(t.shape)}")
            t.copy_(torch.from_numpy(np.ascontiguousarray(value, dtype=np.float32)))
