"""The defence of a run: which aggregator every agent combines its neighbours' parameters with, and
its parameters. Defined once, here, below the wire, and validated here.

The run configuration (:class:`config.RunConfig`'s ``aggregator``, ``trim`` and ``clip``), the plan
in force (:class:`config.plan.Plan`), the coordinator's :class:`protocol.messages.Release` and
:class:`protocol.messages.Command` (``swarm defend``) and the learner
(:func:`agent.aggregators.aggregate`) all hold a :class:`Defence` or its typed fields
(:data:`AggregatorName`, :data:`Trim`, :data:`Clip`); ``swarm defend``'s options are made from
this model. What each aggregator computes is :mod:`agent.aggregators`.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

AGGREGATORS = ("metropolis", "trimmed-mean", "median", "clipped", "projection", "none")
TRIMMING = ("trimmed-mean", "projection")  # the aggregators that take a trim (H)

AggregatorName = Literal[AGGREGATORS]  # type: ignore[valid-type]
Trim = Annotated[int, Field(ge=0)]
Clip = Annotated[float, Field(gt=0, allow_inf_nan=False)]

AGGREGATOR_HELP = ("how an agent combines its parameters with its neighbours': metropolis (eq. 4), trimmed-mean (W-MSR), "
                   "median, clipped (centered clipping), projection (RPBCAC) or none (no consensus: each agent learns alone)")
TRIM_HELP = ("trimmed-mean and projection: H, how many neighbour values above and below the agent's own it drops "
             "(or clips) per coordinate")
CLIP_HELP = "clipped: tau, the L2 distance (per network) by which a neighbour can pull the agent at most"


class Defence(BaseModel):
    """An aggregator and its parameters: ``trim`` (H) for trimmed-mean and projection, ``clip``
    (tau) for clipped. On the wire and in checkpoints a map ``{aggregator, trim, clip}``; a map
    ``{name, trim, clip}`` is read as the same (run files and checkpoints that hold that form)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    aggregator: AggregatorName = Field("metropolis", description=AGGREGATOR_HELP)
    trim: Trim = Field(0, description=TRIM_HELP)
    clip: Clip = Field(1.0, description=CLIP_HELP)

    @model_validator(mode="before")
    @classmethod
    def _name_form(cls, data: Any) -> Any:
        if isinstance(data, dict) and "name" in data and "aggregator" not in data:  # ``name`` for ``aggregator``
            data = {("aggregator" if k == "name" else k): v for k, v in data.items()}
        return data

    @property
    def name(self) -> str:
        return self.aggregator

    @property
    def trims(self) -> bool:
        """Whether it drops (or clips) ``trim`` values on each side: a trimming aggregator with H > 0."""
        return self.aggregator in TRIMMING and self.trim > 0

    @property
    def label(self) -> str:
        """``metropolis``, ``trimmed-mean:1``, ``clipped:0.5``: how episodes.csv names it."""
        if self.aggregator in TRIMMING:
            return f"{self.aggregator}:{self.trim}"
        if self.aggregator == "clipped":
            return f"{self.aggregator}:{self.clip:g}"
        return self.aggregator

    def with_change(self, aggregator: str, trim: int | None = None, clip: float | None = None) -> "Defence":
        """The defence a change to ``aggregator`` sets: its ``trim`` and ``clip``, else these."""
        return Defence(aggregator=aggregator, trim=self.trim if trim is None else trim,
                       clip=self.clip if clip is None else clip)

    def degree_problem(self, degree: int, graph: str) -> str | None:
        """Why this defence cannot run on a graph whose smallest degree is ``degree`` (a trimming
        aggregator needs every agent to have at least 2H+1 neighbours, else it may drop them all), or None."""
        if not self.trims or degree >= 2 * self.trim + 1:
            return None
        largest = max((degree - 1) // 2, 0)
        return (f"{self.aggregator} with H={self.trim} needs every agent to have at least {2 * self.trim + 1} neighbours, "
                f"but {graph} has an agent with {degree}; the largest H for it is {largest}")
