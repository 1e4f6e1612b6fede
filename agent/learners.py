"""The learner of a run's agent, whichever the run's ``learner``: :class:`agent.learner.Learner` (the
paper's) or :class:`agent.ppo.PPOLearner`."""

from __future__ import annotations

import numpy as np
import torch

from agent.behaviours import adversary_settings
from agent.detection import Detection
from agent.learner import Learner
from environment.world import Spaces


def make_learner(cfg, weights: np.ndarray, agent_id: int, spaces: Spaces | None = None) -> Learner:
    """Agent ``agent_id`` of the run configured by ``cfg`` (a ``config.RunConfig``), its networks
    sized by its world's ``spaces`` (:func:`environment.registry.spaces_of`)."""
    from environment.registry import spaces_of

    torch.set_num_threads(1)  # same kernels, same float sums, whichever process runs the agent
    common = {"weights": weights, "behaviour": cfg.behaviours()[agent_id], "adversary": adversary_settings(cfg),
              "detection": Detection(cfg.detect_threshold, cfg.detect_rounds, cfg.detect), "param_limit": cfg.param_limit,
              "spaces": spaces or spaces_of(cfg), "seed": cfg.seed, "share": cfg.share, "agent_index": cfg.agent_index}
    if cfg.learner == "ppo":
        from agent.ppo import PPOLearner
        from runtime.threads import single_blas_thread

        single_blas_thread()
        return PPOLearner(agent_id, cfg.agents, cfg.learning, cfg.ppo, rounds=cfg.episodes, **common)
    return Learner(agent_id, cfg.agents, cfg.learning, **common)
