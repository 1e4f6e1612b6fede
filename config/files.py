"""Reading a configuration: its file, and the one-line errors that name the field (or the flag) at fault."""

from __future__ import annotations

import re
from pathlib import Path

import yaml
from pydantic import ValidationError

from consensus_swarm.topologies import describe_yaml_error


class ConfigError(ValueError):
    """A configuration that cannot run; the message is one line naming the field and the fix."""



ENDPOINT = re.compile(r"(tcp|udp|tls|quic|ws)/([^\s/]+):(\d{1,5})")  # a Zenoh endpoint, e.g. tcp/127.0.0.1:7447


def check_endpoint(value: str, name: str) -> str:
    """``value`` if it is a Zenoh endpoint with a port in 1..65535; else ValueError naming ``name``."""
    m = ENDPOINT.fullmatch(value)
    if not m or not 1 <= int(m.group(3)) <= 65535:
        raise ValueError(f"{name}: {value!r} is not a Zenoh endpoint with a port in 1..65535; write it like tcp/127.0.0.1:7447")
    return value


def describe_validation_error(exc: ValidationError, flags: dict[str, str] | None = None) -> tuple[str, str]:
    """The first problem of a pydantic error as ``(field, "field: message (got value)")``.

    ``field`` is the config field at fault; ``flags`` maps fields to the CLI flags that name them
    in the message."""
    err = exc.errors()[0]
    loc = ".".join(str(p) for p in err["loc"])
    msg = err["msg"].removeprefix("Value error, ")
    if err["type"] == "extra_forbidden":
        return loc, f"{loc}: unknown field; remove it or fix its spelling (the fields are listed in the README)"
    if not loc and ":" in msg:  # the model's own checks start with the field they are about
        loc, msg = (part.strip() for part in msg.split(":", 1))
    if "input" in err and err["type"] not in ("value_error", "missing") and not isinstance(err["input"], dict):
        msg += f" (got {err['input']!r})"
    name = (flags or {}).get(loc, loc)
    return loc, f"{name}: {msg}" if name else msg


def load_config_file(path: Path) -> dict:
    """Read a YAML config into a plain mapping, with one-line errors naming the file."""
    try:
        data = yaml.safe_load(Path(path).read_text())
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config ({exc.strerror or exc})") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: {describe_yaml_error(exc)}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a config must be a mapping of fields, got {type(data).__name__}")
    return data


