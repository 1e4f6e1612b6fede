"""Where a swarm run's processes are and how they meet: none of it changes the numbers.

:class:`Meeting` is what every process needs to find its run's bus (``swarm run`` and the
``swarm agent`` / ``swarm env`` that join it); :class:`Deployment` adds what only the coordinator
decides: which processes it starts itself and where the master secret is.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from consensus_swarm.config import ConfigError, check_endpoint, describe_validation_error

RUN_ID = re.compile(r"[A-Za-z0-9_-]{1,64}")

STAR_ABOVE = 32  # agents: a local run of more links every process to the hub alone (--links auto)


class Meeting(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    connect: str | None = Field(None, description="meet at this router (`swarm router` or zenohd), e.g. tcp/10.0.0.1:7447, "
                                                  "instead of hosting the hub")
    run_id: str | None = Field(None, description="the run's name on the bus, which processes on other hosts join with --run "
                                                 "(default: random)")
    zenoh_config: Path | None = Field(None, description="a Zenoh JSON5 config file under every session of the run (TLS, "
                                                        "user/password; see deploy/zenoh)")
    join_timeout: float = Field(120.0, gt=0, description="seconds to wait for the router and for processes started elsewhere")

    @field_validator("connect")
    @classmethod
    def _endpoint(cls, value):
        return None if value is None else check_endpoint(value, "connect")

    @field_validator("run_id")
    @classmethod
    def _run_id(cls, value):
        if value is not None and not RUN_ID.fullmatch(value):
            raise ValueError(f"{value!r} must be 1-64 letters, digits, '-' or '_'")
        return value

    @field_validator("zenoh_config")
    @classmethod
    def _config_file(cls, value):
        if value is not None and not Path(value).is_file():
            raise ValueError(f"{value}: no such file")
        return value


class Deployment(Meeting):
    spawn: Literal["all", "env", "none"] = Field("all", description="which processes this command starts: all | env | none; "
                                                                    "the others join from other hosts (needs --connect)")
    links: Literal["auto", "mesh", "star"] = Field("auto",
            description="a local run's Zenoh links: mesh (every process to every other: one hop, fastest for a few dozen "
                        "processes), star (every process to the coordinator's hub, which routes: what a hundred need), auto "
                        "(mesh up to 32 agents)")
    fork_server: bool = Field(True, description="start this host's processes of the run from a fork server that has imported "
                                                "torch and numpy once: they share those pages and start in milliseconds "
                                                "(--no-fork-server: each a fresh program)")
    secret_file: Path | None = Field(None, description="the run's master secret, mode 0600; made if missing (default: "
                                                       "OUT/secret); it stays with the coordinator: other hosts get their "
                                                       "role's credentials (swarm credentials issue)")

    @model_validator(mode="after")
    def _spawn_needs_router(self) -> "Deployment":
        if self.spawn != "all" and self.connect is None:
            raise ValueError(f"spawn: --spawn {self.spawn}: processes on other hosts join through a router; "
                             "start `swarm router` and pass --connect ENDPOINT")
        return self


def build(model: type[Meeting], values: dict, flags: dict[str, str]) -> Meeting:
    """``model`` from ``values``, with one-line errors naming the flag (``flags``: field -> flag)."""
    try:
        return model.model_validate({k: v for k, v in values.items() if v is not None})
    except ValidationError as exc:
        _, line = describe_validation_error(exc, flags)
        raise ConfigError(line) from None
