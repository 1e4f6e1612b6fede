"""A study as a file: its grid's axes and its fixed settings in YAML, read into :class:`GridArguments`.

A study file names its grid (``paper``, ``attacks``, ``resilience`` or ``navigation``: which
axes its runs span beyond those the file gives, and how they are named, :mod:`experiments.running.grids`),
its seeds, the fixed settings of every run under ``run:`` and the values of every axis under
``axes:``, each key spelled as ``swarm run``'s flag without its dashes (``episodes``,
``ppo-epochs``, ``agent-index``; an axis ``aggregator``, ``share``, ``reward``, ``episode-end``,
``malicious`` as ``ID:KIND``). Whatever the file leaves out is the grid's own study's
(``experiments/running/studies/GRID.yaml``, the defaults of ``swarm reproduce --grid GRID``),
and a key that study has not is refused: a grid has the axes and settings its file lists, and
no more. ``quick:`` holds the ``--quick`` preset, ``KEY: VALUE`` as ``--set`` takes them.

Every value is checked with the models of ``swarm run`` (a field's type and bounds, then every
run configuration of the first seed), and a problem is one line naming the key and where it was
given: the file (``STUDY.yaml: run.episodes: ...``), ``--set KEY`` or ``--quick``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from consensus_swarm.agent import sharing
from consensus_swarm.agent.behaviours import ADVERSARIES, canonical
from consensus_swarm.config import ConfigError, RunConfig, describe_validation_error, load_config_file
from consensus_swarm.experiments.running import grids
from consensus_swarm.experiments.running.grids import EPISODE_ENDS, PAPER_GRID_REWARDS, GridArguments, ReproduceError

GRIDS = tuple(grids.GRIDS)
LAYOUTS = Path(__file__).resolve().parent / "studies"  # each grid's own study: its axes, settings, defaults
DOCS = Path(__file__).resolve().parents[2] / "docs"  # the shipped studies, docs/<study>/study.yaml (in a checkout)
STUDY_FILE = "study.yaml"
SECTIONS = ("run", "axes", "step-schedule", "quick")  # the mappings of a study (a --set KEY.FIELD names one's field)


class _Part(BaseModel):
    model_config = ConfigDict(extra="forbid", alias_generator=lambda name: name.replace("_", "-"), populate_by_name=True)


class StepSchedule(_Part):
    """The attacks grid's step-schedule runs: a consensus round per step, a budget of their own."""

    episodes: int = Field(ge=1)
    steps: int = Field(ge=1)


class Axes(_Part):
    """The values every run of the study is made for, each list one axis (a grid has some of them)."""

    malicious: list[str] | None = None  # ID:KIND, one agent made malicious per run (and a run with none)
    aggregator: list[str] | None = None
    share: list[str] | None = None
    reward: list[str] | None = None
    episode_end: list[Literal["fixed", "consensus"]] | None = None


class Study(_Part):
    grid: Literal["paper", "attacks", "resilience", "navigation"]
    seeds: int = Field(ge=1)
    run: dict[str, Any] = {}
    axes: Axes = Axes()
    step_schedule: StepSchedule | None = None
    attack_alone: bool | None = None
    quick: dict[str, Any] = {}


@dataclass(frozen=True)
class Spelling:
    """How a ``run:`` key names a field of the run configuration: ``swarm run``'s flag without its dashes."""

    flags: dict[str, str]  # field path -> its swarm run flag, "ppo.epochs" -> "--ppo-epochs"

    def path(self, key: str) -> str | None:
        return next((p for p, f in self.flags.items() if f == "--" + key), None)

    def key(self, path: str) -> str:
        return self.flags[path].removeprefix("--")


def read_yaml(path: Path) -> dict:
    """A study file as a mapping; a one-line error naming the file."""
    try:
        return load_config_file(path)
    except ConfigError as exc:
        raise ReproduceError(f"{exc} (a study file: grid:, seeds:, run:, axes:)") from None


def shipped() -> dict[str, Path]:
    """The study files ``--grid NAME`` names: each grid's own, then every ``docs/NAME/study.yaml``."""
    found = {g: LAYOUTS / f"{g}.yaml" for g in GRIDS}
    for path in sorted(DOCS.glob(f"**/{STUDY_FILE}")):
        found.setdefault(path.parent.relative_to(DOCS).as_posix(), path)
    return found


def grid_file(name: str) -> Path:
    files = shipped()
    if name not in files:
        raise ReproduceError(f"--grid: unknown study {name!r}; choose one of {', '.join(files)}, or pass a study file")
    return files[name]


def parse_value(text: str):
    """A ``--set`` value: JSON, else YAML (``[none, metropolis]``), else the text itself."""
    try:
        return json.loads(text)
    except ValueError:
        pass
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def _place(study: dict, key: str) -> tuple[str, str | None]:
    """Where a ``--set`` key goes: (section, field) or (top-level key, None)."""
    section, dot, field = key.partition(".")
    if dot:
        return section, field
    if key.replace("-", "_") in Study.model_fields:
        return key, None
    for section in ("axes", "run"):  # (the grid's own study's sections first: attacks has reward in run)
        if key in (study.get(section) or {}):
            return section, key
    return ("axes" if key.replace("-", "_") in Axes.model_fields else "run"), key


@dataclass
class _Given:
    """The study being read: its mapping, and where each key was given (for the errors)."""

    data: dict
    origin: dict[str, str]  # "run.episodes" -> "STUDY.yaml: run.episodes" | "--set episodes" | "--quick: episodes"

    def put(self, key: str, value, origin: str) -> None:
        where, field = _place(self.data, key)
        if where == "grid":
            raise ReproduceError(f"{origin}: the grid is the study's; choose another study file or --grid")
        if field is None:
            self.data[where] = value
            self.origin[where] = origin
            return
        if where not in SECTIONS:
            raise ReproduceError(f"{origin}: {where} is not a section of a study; choose one of {', '.join(SECTIONS)}")
        section = self.data.setdefault(where, {})
        if not isinstance(section, dict):
            raise ReproduceError(f"{self.origin.get(where, where)}: must be a mapping of its keys (got {section!r})")
        section[field] = value
        self.origin[f"{where}.{field}"] = origin

    def where(self, key: str) -> str:
        """Where ``key`` (or the key holding it: ``axes.reward`` of ``axes.reward.0``) was given."""
        parts = key.split(".")
        return next((self.origin[k] for k in (".".join(parts[:n]) for n in range(len(parts), 0, -1)) if k in self.origin),
                    key)


def load(study: Path | None, sets: list[tuple[str, object, str]], *, quick: bool, spelling: Spelling,
         base: dict | None = None) -> GridArguments:
    """The arguments of a study: ``base`` (a study mapping), else the file ``study``, over its grid's
    own study, then its ``quick`` preset (with ``quick``), then ``sets`` ((key, value, origin), in order)."""
    if base is not None:
        own, name = base, "the study of --out"
    else:
        own, name = read_yaml(study), str(study)
    grid = own.get("grid")
    if grid not in GRIDS:
        raise ReproduceError(f"{name}: grid: {grid!r} is not a grid; choose one of {', '.join(GRIDS)}")
    layout = read_yaml(LAYOUTS / f"{grid}.yaml")
    given = _Given({k: dict(v) if isinstance(v, dict) else v for k, v in layout.items()}, {})
    for key, value in own.items():
        if key in SECTIONS and isinstance(value, dict) and isinstance(layout.get(key), dict):
            for field, v in value.items():
                given.put(f"{key}.{field}", v, f"{name}: {key}.{field}")
        elif key != "grid":
            given.put(key, value, f"{name}: {key}")
    if quick:
        for key, value in (given.data.get("quick") or {}).items():
            given.put(key, value, f"--quick: {key}")
    for key, value, origin in sets:
        given.put(key, value, origin)
    _refuse_foreign(given, layout, spelling)
    try:
        checked = Study.model_validate(given.data)
    except ValidationError as exc:
        field, line = describe_validation_error(exc)
        raise ReproduceError(f"{given.where(field)}: {line.partition(': ')[2]}") from None
    return arguments(checked, given, spelling)


def _refuse_foreign(given: _Given, layout: dict, spelling: Spelling) -> None:
    """A key the grid's own study has not: not a setting or an axis of this grid."""
    grid = layout["grid"]
    for key in list(given.data):
        if key not in layout:
            raise ReproduceError(f"{given.where(key)}: the {grid} grid has no {key}; its study has "
                                 f"{', '.join(k for k in layout if k != 'grid')}")
    for section in ("run", "axes", "step-schedule"):
        for field in given.data.get(section) or {}:
            known = field in (layout.get(section) or {})
            if section == "run" and not known and field.startswith("ppo-") and "learner" in layout["run"]:
                known = spelling.path(field) is not None  # (the ppo learner's settings: any of them)
            if not known:
                what = {"run": "a setting", "axes": "an axis", "step-schedule": "a field"}[section]
                raise ReproduceError(f"{given.where(f'{section}.{field}')}: not {what} of the {grid} grid; its "
                                     f"{section}: {', '.join(layout.get(section) or {})}")


def _field_type(path: str):
    """The type of a run configuration field (``ppo.epochs``: a nested model's), with its bounds."""
    model, *parts = RunConfig, *path.split(".")
    for part in parts[:-1]:
        model = model.model_fields[part].annotation
    info = model.model_fields[parts[-1]]
    return TypeAdapter(Annotated[info.annotation, info])


def _run_values(study: Study, given: _Given, spelling: Spelling) -> dict[str, object]:
    """The ``run:`` settings by field path, each checked as the run configuration checks it."""
    values = {}
    for key, value in study.run.items():
        path = spelling.path(key)
        if path is None:
            raise ReproduceError(f"{given.where(f'run.{key}')}: not a flag of swarm run")
        try:
            values[path] = _field_type(path).validate_python(value)
        except ValidationError as exc:
            _, line = describe_validation_error(exc)
            raise ReproduceError(f"{given.where(f'run.{key}')}: {line}") from None
    return values


def _axis(study: Study, given: _Given, name: str, check) -> tuple | None:
    values = getattr(study.axes, name.replace("-", "_"))
    if values is None:
        return None
    out = []
    for value in values:
        try:
            v = check(value)
        except ValueError as exc:
            raise ReproduceError(f"{given.where(f'axes.{name}')}: {exc}") from None
        if v in out:
            raise ReproduceError(f"{given.where(f'axes.{name}')}: {value} twice; list each value once")
        out.append(v)
    return tuple(out)


def _malicious(value: str) -> tuple[int, str]:
    who, sep, kind = str(value).partition(":")
    if not sep or not who.strip().isdigit():
        raise ValueError(f"{value!r} is not ID:KIND (0:adversarial: agent 0 of the {', '.join(ADVERSARIES)} kind)")
    kind = canonical(kind.strip())
    if kind == "cooperative":
        raise ValueError(f"cooperative is not an adversary kind (every study runs its agents without one too); "
                         f"choose from {', '.join(ADVERSARIES)}")
    return int(who), kind


def _choice(choices: tuple[str, ...], what: str):
    def check(value: str) -> str:
        if value not in choices:
            raise ValueError(f"unknown {what} {value!r}; choose from {', '.join(choices)}")
        return value
    return check


def arguments(study: Study, given: _Given, spelling: Spelling) -> GridArguments:
    """The study's :class:`GridArguments`: its keys, each onto the field it sets; checked whole."""
    from consensus_swarm.protocol.defence import AGGREGATORS

    run = _run_values(study, given, spelling)
    ppo = tuple(sorted((p.removeprefix("ppo."), v) for p, v in run.items() if p.startswith("ppo.")))
    if ppo and run.get("learner", "paper") != "ppo":
        raise ReproduceError(f"{given.where('run.' + spelling.key('ppo.' + ppo[0][0]))}: a setting of the ppo learner; "
                             "set learner: ppo")
    malicious = _axis(study, given, "malicious", _malicious) or ()
    ids = sorted({who for who, _ in malicious})
    agents = run.get("agents", 5)
    where = given.where("axes.malicious")
    if len(ids) > 1:
        raise ReproduceError(f"{where}: every value names the same agent (a run makes one agent malicious); got {ids}")
    if ids and "agents" not in study.run and ids[0] != 0:
        raise ReproduceError(f"{where}: the {study.grid} grid makes agent 0 (the paper's Agent 1) malicious; write 0:KIND")
    if ids and not 0 <= ids[0] < agents:
        raise ReproduceError(f"{where}: {ids[0]} is not an agent of a run of {agents} agents; choose 0 to {agents - 1}")
    fields: dict[str, object] = {"grid": study.grid, "seeds": study.seeds, "adversaries": tuple(k for _, k in malicious),
                                 "malicious_agent": ids[0] if ids else 0, "rewards": ()}
    for path, name in (("episodes", "episodes"), ("steps", "steps"), ("transport", "transport"), ("env", "env"),
                       ("agents", "agents"), ("learner", "learner"), ("worlds", "worlds"), ("agent_index", "agent_index")):
        if path in run:
            fields[name] = run[path]
    if "reward" in run:
        fields["rewards"] = (run["reward"],)
    if ppo:
        fields["ppo"] = ppo
    rewards = _axis(study, given, "reward", _choice(PAPER_GRID_REWARDS, "reward"))
    if rewards is not None:
        fields["rewards"] = rewards
    ends = _axis(study, given, "episode-end", str)
    if ends is not None:
        if not ends:
            raise ReproduceError(f"{given.where('axes.episode-end')}: list fixed, consensus or both")
        fields["episode_end"] = next(k for k, v in EPISODE_ENDS.items() if set(v) == set(ends))
    aggregators = _axis(study, given, "aggregator", _choice(AGGREGATORS, "aggregator"))
    if aggregators is not None:
        fields["aggregators"] = aggregators
    shares = _axis(study, given, "share", sharing.parse)
    if shares is not None:
        fields["shares"] = shares or (sharing.DEFAULT,)
    if study.step_schedule is not None:
        fields["step_episodes"], fields["step_steps"] = study.step_schedule.episodes, study.step_schedule.steps
    if study.attack_alone:
        if "none" not in fields.get("aggregators", ()):
            raise ReproduceError(f"{given.where('attack-alone')}: the adversary kinds under the aggregator none need none "
                                 "among the aggregators (axes.aggregator)")
        fields["attack_alone"] = True
    if fields.get("agent_index") and not any("actor" in sharing.networks(s) for s in fields.get("shares", (sharing.DEFAULT,))):
        raise ReproduceError(f"{given.where('run.agent-index')}: it tells a shared actor which agent it acts for; add a share "
                             "with actor to axes.share (it applies to the configurations that share the actor)")
    args = GridArguments(**fields)
    _check_runs(args, given, spelling)
    return args


def _check_runs(args: GridArguments, given: _Given, spelling: Spelling) -> None:
    """Refuse before any run what a run configuration of the study would refuse (the first seed's:
    the others differ only in it)."""
    configurations = args.configurations()
    for c in configurations[: len(configurations) // args.seeds]:
        try:
            c.run_config(args.transport)
        except ValidationError as exc:
            field, line = describe_validation_error(exc)
            key = f"run.{spelling.key(field)}" if field in spelling.flags else ""
            if key.removeprefix("run.") in (given.data.get("run") or {}):
                raise ReproduceError(f"{given.where(key)}: {line.partition(': ')[2]}") from None
            raise ReproduceError(f"{c.name}: {line}") from None


def to_study(args: GridArguments, spelling: Spelling) -> dict:
    """The study file of ``args`` (a manifest's): the keys its grid's study has, no more."""
    layout = read_yaml(LAYOUTS / f"{args.grid}.yaml")
    run = {"episodes": args.episodes, "steps": args.steps, "transport": args.transport}
    if "env" in layout["run"]:
        run |= {"env": args.env, "agents": args.agents}
        if args.learner != "paper":
            run |= {"learner": args.learner, "worlds": args.worlds}
        run |= {spelling.key(f"ppo.{k}"): v for k, v in args.ppo}
        if args.agent_index:
            run["agent-index"] = True
    values = {"episode-end": list(EPISODE_ENDS[args.episode_end]), "reward": list(args.rewards),
              "aggregator": list(args.aggregators), "share": list(args.shares),
              "malicious": [f"{args.malicious_agent}:{k}" for k in args.adversaries]}
    if "reward" in layout["run"]:
        run["reward"] = args.rewards[0]
    study: dict = {"grid": args.grid, "seeds": args.seeds, "run": run, "axes": {k: values[k] for k in layout["axes"]}}
    if "step-schedule" in layout:
        study["step-schedule"] = {"episodes": args.step_episodes, "steps": args.step_steps}
    if args.attack_alone:
        study["attack-alone"] = True
    return study
