"""The run configuration and what it is made of, validated pydantic models loadable from YAML.

The coordinator builds it from a file and CLI flags and writes it, resolved, into the run
directory; every process of the swarm receives it when it joins the run. It is made of the
packages' own settings (the learner's :class:`agent.settings.LearningConfig`, the reward names of
:mod:`environment.rewards`, the adversary kinds of :mod:`agent.behaviours`, the graphs of
:mod:`topologies`, the defence of :mod:`protocol.defence`).

* :mod:`config.run`: :class:`RunConfig`, in sections, and :func:`build_config` (a file and flags);
* :mod:`config.changes`: :class:`Change`, scheduled or injected, and inline topologies;
* :mod:`config.files`: reading a config file, :class:`ConfigError` and its one-line messages;
* :mod:`config.plan`: what is in force when (the coordinator's :class:`config.plan.Plan`);
* :mod:`config.deployment`: where a swarm's processes are and how they meet.

The names below are importable from ``config`` itself, so that code using a configuration need
not know which module defines each.
"""

from consensus_swarm.agent.settings import LearningConfig, PPOConfig
from consensus_swarm.config.changes import Change, InlineTopology, check_aggregator, inline, topology_spec
from consensus_swarm.config.files import ConfigError, check_endpoint, describe_validation_error, load_config_file
from consensus_swarm.config.run import (
    EPISODE_FRAME_BYTES_PER_AGENT_STEP,
    EPISODE_FRAME_OVERHEAD,
    GRID_FIELDS,
    SECTIONS,
    RunConfig,
    build_config,
)

__all__ = ["Change", "ConfigError", "EPISODE_FRAME_BYTES_PER_AGENT_STEP", "EPISODE_FRAME_OVERHEAD", "GRID_FIELDS",
           "InlineTopology", "LearningConfig", "PPOConfig", "RunConfig", "SECTIONS", "build_config", "check_aggregator",
           "check_endpoint", "describe_validation_error", "inline", "load_config_file", "topology_spec"]
