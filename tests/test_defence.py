"""The one typed defence (protocol.defence.Defence): what it accepts, and the forms earlier
versions wrote on the bus and in checkpoints, which are still read."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from consensus_swarm.config import RunConfig
from consensus_swarm.config.plan import Plan
from consensus_swarm.protocol.defence import AGGREGATORS, Defence
from consensus_swarm.protocol.messages import Command, Release, validate_body


def test_a_defence_is_checked_once_and_labelled():
    assert (
        Defence(aggregator="trimmed-mean", trim=2).label == "trimmed-mean:2"
        and Defence(aggregator="clipped", clip=0.5).label == "clipped:0.5"
    )
    for bad in ({"aggregator": "mean-ish"}, {"trim": -1}, {"clip": 0}, {"clip": float("inf")}, {"other": 1}):
        with pytest.raises(ValidationError):
            Defence.model_validate(bad)
    assert "none" in AGGREGATORS and Defence(aggregator="none").label == "none"


def test_the_run_the_plan_and_the_release_hold_the_same_defence():
    cfg = RunConfig(aggregator="clipped", clip=0.25)
    plan = Plan.from_config(cfg)
    assert plan.aggregator == cfg.defence() == Defence(aggregator="clipped", trim=1, clip=0.25)
    release = Release(episode=0, epoch=0, behaviours=[], topology_name="x", edges=[], aggregator=plan.aggregator)
    assert validate_body(Release, release.model_dump()).aggregator == plan.aggregator


def test_what_earlier_versions_wrote_is_still_read():
    """A release of the code before Defence ({name, trim, clip}, or {} for none) and a checkpoint's plan."""
    old = {"episode": 3, "epoch": 1, "behaviours": ["cooperative"] * 3, "topology_name": "complete-3",
           "edges": [[0, 1], [0, 2], [1, 2]], "aggregator": {"name": "trimmed-mean", "trim": 1, "clip": 1.0}}
    assert validate_body(Release, old).aggregator == Defence(aggregator="trimmed-mean", trim=1)
    assert validate_body(Release, {**old, "aggregator": {}}).aggregator is None
    plan = Plan.from_config(RunConfig(agents=3)).to_dict()
    plan["aggregator"] = {"name": "median", "trim": 0, "clip": 1.0}
    assert Plan.from_dict(plan).aggregator == Defence(aggregator="median")


def test_a_defend_command_is_typed_by_the_defence():
    assert Command(op="defend", aggregator="none").aggregator == "none"
    for bad in ({"aggregator": "nope"}, {"aggregator": "clipped", "clip": -1}, {"aggregator": "median", "trim": -2}):
        with pytest.raises(ValidationError):
            Command(op="defend", **bad)


def test_an_aggregator_change_keeps_the_trim_and_clip_in_force_unless_it_names_its_own():
    """What ``swarm defend`` and a configuration's ``{episode, aggregator}`` change schedule."""
    from consensus_swarm.config import Change

    plan = Plan.from_config(RunConfig(agents=5, aggregator="trimmed-mean", trim=1, clip=0.5))
    assert plan.aggregator.with_change("median") == Defence(aggregator="median", trim=1, clip=0.5)
    assert plan.aggregator.with_change("clipped", clip=2.0) == Defence(aggregator="clipped", trim=1, clip=2.0)
    plan.schedule(Change(episode=3, aggregator="metropolis"), 5)
    assert plan.aggregator_of(plan.pending[0]) == Defence(aggregator="metropolis", trim=1, clip=0.5)
