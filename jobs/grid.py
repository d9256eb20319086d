"""Grid files: YAML -> the list of job configs they describe.

A grid is ``seeds x grid`` (a cartesian product) on top of shared ``config``,
with per-point ``overrides`` and without the ``exclude`` points; see design.md. Every
error is a :class:`GridError` naming the file and the key that caused it.

``needs`` maps a parameter of this grid's experiment to an artefact of another
grid's jobs::

    needs:
      input:                      # the parameter that receives the artefact's path
        grid: producer            # the grid whose jobs register the artefact
        artefact: selftest_output # the name they register it under (default: the parameter's name)
        match: [seed]             # keys whose values the producer's config must share with this job
        where: {steps: 20}        # fixed values the producer's config must have

Each job must match exactly one producer job (checked at submit time); it is
not claimed until that job is done, and then gets the artefact's path as
``config[parameter]``.
"""
from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from rpp.experiments import yamlconf

from rpp.experiments import ValidationError, get

TOP_KEYS = {"name", "experiment", "seeds", "grid", "config", "overrides", "exclude", "needs",
            "priority", "max_attempts"}


MAX_JOBS = 100_000  # a grid larger than this needs allow_large (jobs.submit --allow-large)
MAX_GRID_BYTES = 1 << 20
INT32 = (-(2**31), 2**31 - 1)


class GridError(ValueError):
    """A grid file (or a command-line override of it) is invalid."""

    def __init__(self, source: str, key: str | None, message: str):
        where = f"{source}: {key}" if key else source
        if len(message) > 300:  # a message quotes values: never a megabyte of them
            message = message[:300] + "..."
        super().__init__(f"{where}: {message}")


@dataclass
class Need:
    """An artefact a job needs from a job of another grid."""

    name: str  # the parameter of the consuming job that receives the artefact's path
    grid: str
    match: dict[str, Any]  # key -> value the producer's config must have
    artefact: str = ""  # the name the producer registers it under; "" means ``name``

    def __post_init__(self):
        self.artefact = self.artefact or self.name


@dataclass
class JobSpec:
    grid: str
    experiment: str
    config: dict[str, Any]
    priority: int = 0
    max_attempts: int = 3
    needs: list[Need] = field(default_factory=list)

    @property
    def config_hash(self) -> str:
        try:
            identity = get(self.experiment).identity(self.config)
        except KeyError:
            identity = self.config
        return config_hash(self.grid, self.experiment, identity)


def config_hash(grid: str, experiment: str, config: dict) -> str:
    """Canonical hash of a job: same grid, experiment and config -> same hash, in any key order."""
    blob = json.dumps({"grid": grid, "experiment": experiment, "config": config},
                      sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def load(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> dict:
    """Read a grid file and apply ``key.sub=value`` overrides (values parsed as YAML)."""
    source = str(path)
    try:
        if Path(path).stat().st_size > MAX_GRID_BYTES:
            raise GridError(source, None, f"the grid file is larger than {MAX_GRID_BYTES >> 20} MiB")
        text = Path(path).read_text()
    except OSError as e:
        raise GridError(source, None, f"cannot read grid file: {e.strerror}") from None
    except UnicodeDecodeError:
        raise GridError(source, None, "cannot read grid file: not UTF-8 text") from None
    try:
        doc = yamlconf.load(text)
    except yamlconf.TooLarge as e:
        raise GridError(source, None, str(e)) from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise GridError(source, None, f"invalid YAML: {where}{problem}") from None
    if not isinstance(doc, dict):
        raise GridError(source, None, "a grid file must be a YAML mapping (name:, experiment:, ...)")
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise GridError(source, item, "overrides take the form key=value or key.sub=value")
        try:
            parsed = yamlconf.load(value) if value else ""
        except yaml.YAMLError:
            raise GridError(source, key, f"cannot parse value {value!r}") from None
        node = doc
        parts = key.split(".")
        for part in parts[:-1]:
            if node.get(part) is None:
                node[part] = {}
            if not isinstance(node[part], dict):
                raise GridError(source, key, f"{part!r} is not a mapping")
            node = node[part]
        node[parts[-1]] = parsed
    return doc


def expand(doc: dict, source: str = "<grid>", allow_large: bool = False) -> list[JobSpec]:
    """All jobs of a grid document, validated against the experiment's schema.

    A grid of more than :data:`MAX_JOBS` points is refused before it is expanded, unless ``allow_large``.
    """
    unknown = set(doc) - TOP_KEYS
    if unknown:
        key = sorted(unknown)[0]
        raise GridError(source, key, f"unknown top-level key (expected {', '.join(sorted(TOP_KEYS))})")
    name = doc.get("name")
    if not isinstance(name, str) or not name:
        raise GridError(source, "name", "required: a non-empty string naming the grid")
    exp_name = doc.get("experiment")
    if not isinstance(exp_name, str):
        raise GridError(source, "experiment", "required: the name of a registered experiment")
    try:
        exp = get(exp_name)
    except KeyError as e:
        raise GridError(source, "experiment", e.args[0]) from None

    seeds = doc.get("seeds", [0])
    if isinstance(seeds, bool) or not (isinstance(seeds, int) or isinstance(seeds, list)):
        raise GridError(source, "seeds", "a count (3 -> seeds 0, 1, 2) or a list of integers")
    if isinstance(seeds, int):
        if seeds < 1:
            raise GridError(source, "seeds", f"need at least one seed, got {seeds}")
        if seeds > MAX_JOBS and not allow_large:
            raise GridError(source, "seeds", f"{seeds} seeds is more than {MAX_JOBS} jobs (jobs.submit --allow-large)")
        seeds = list(range(seeds))
    if not seeds or not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        raise GridError(source, "seeds", "a count or a non-empty list of integers")

    axes = _mapping(doc, "grid", source)
    for key, values in axes.items():
        if not isinstance(values, list):
            axes[key] = [values]
        elif not values:
            raise GridError(source, f"grid.{key}", "empty list: the grid would have no points")
    config = _mapping(doc, "config", source)
    overlap = set(config) & set(axes)
    if overlap:
        raise GridError(source, f"config.{sorted(overlap)[0]}", "set both in config and in grid")
    if "seed" in axes or "seed" in config:
        raise GridError(source, "seed", "set seeds with the top-level 'seeds:' key")

    overrides = _list_of_mappings(doc, "overrides", source)
    for i, ov in enumerate(overrides):
        bad = set(ov) - {"match", "set"}
        if bad or not isinstance(ov.get("match", {}), dict) or not isinstance(ov.get("set"), dict):
            raise GridError(source, f"overrides[{i}]", "each override is {match: {...}, set: {...}}")
    excludes = _list_of_mappings(doc, "exclude", source)
    needs = _needs(doc, source)
    priority = _int(doc, "priority", 0, source)
    max_attempts = _int(doc, "max_attempts", 3, source)
    if max_attempts < 1 or max_attempts > 1000:
        raise GridError(source, "max_attempts", f"must be between 1 and 1000, got {max_attempts}")
    if not INT32[0] <= priority <= INT32[1]:
        raise GridError(source, "priority", f"must fit a 32-bit integer, got {priority}")
    points = len(seeds)
    for values in axes.values():
        points *= len(values)
    if points > MAX_JOBS and not allow_large:
        raise GridError(source, "grid", f"{points} points (seeds x grid) is more than {MAX_JOBS} jobs; "
                                        "split the grid, or pass jobs.submit --allow-large")

    keys = list(axes)
    specs: list[JobSpec] = []
    for values in itertools.product(*(axes[k] for k in keys)):
        point = dict(zip(keys, values))
        for seed in seeds:
            full = {**point, "seed": seed}
            if any(_matches({**config, **full}, ex) for ex in excludes):
                continue
            cfg = {**config, **point}
            where = {k: "config" for k in config} | {k: "grid" for k in point}
            for i, ov in enumerate(overrides):
                if _matches({**config, **full}, ov.get("match", {})):
                    cfg.update(ov["set"])
                    where.update({k: f"overrides[{i}].set" for k in ov["set"]})
            cfg["seed"] = seed
            try:
                cfg = exp.validate(cfg, pending=[n.name for n in needs])  # paths filled in when claimed
            except ValidationError as e:
                prefix = where.get(e.key, "seeds" if e.key == "seed" else "needs" if e.key else None)
                key = f"{prefix}.{e.key}" if prefix and e.key else e.key
                raise GridError(source, key, e.message) from None
            job_needs = []
            for n in needs:
                missing = [k for k in n.match if k not in cfg]
                if missing:
                    raise GridError(source, f"needs.{n.name}.match", f"{missing[0]!r} is not a parameter of these jobs")
                job_needs.append(Need(n.name, n.grid, {k: cfg[k] for k in n.match} | n.where, n.artefact))
            specs.append(JobSpec(name, exp_name, cfg, priority, max_attempts, job_needs))
    if not specs:
        raise GridError(source, "exclude" if excludes else "grid", "the grid has no jobs left")
    return specs


def load_specs(path: str | Path, overrides=(), allow_large: bool = False) -> list[JobSpec]:
    """:func:`load` then :func:`expand`."""
    return expand(load(path, overrides), str(path), allow_large)


def _matches(point: dict, pattern: dict) -> bool:
    return all(k in point and point[k] == v for k, v in pattern.items())


def _mapping(doc, key, source) -> dict:
    value = doc.get(key) or {}
    if not isinstance(value, dict):
        raise GridError(source, key, "must be a mapping")
    return dict(value)


def _list_of_mappings(doc, key, source) -> list[dict]:
    value = doc.get(key) or []
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise GridError(source, key, "must be a list of mappings")
    return value


def _int(doc, key, default, source) -> int:
    value = doc.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int):
        raise GridError(source, key, f"must be an integer, got {value!r}")
    return value


@dataclass
class _NeedDecl:
    name: str
    grid: str
    match: list[str]
    where: dict
    artefact: str


def _needs(doc, source) -> list[_NeedDecl]:
    raw = doc.get("needs") or {}
    if not isinstance(raw, dict):
        raise GridError(source, "needs", "must map parameter names to {grid:, artefact:, match: [...], where: {...}}")
    out = []
    for name, spec in raw.items():
        key = f"needs.{name}"
        if not isinstance(spec, dict) or not isinstance(spec.get("grid"), str):
            raise GridError(source, key, "needs {grid: NAME, artefact: NAME, match: [keys], where: {key: value}}")
        bad = set(spec) - {"grid", "artefact", "match", "where"}
        if bad:
            raise GridError(source, f"{key}.{sorted(bad)[0]}", "unknown key (expected grid, artefact, match, where)")
        artefact = spec.get("artefact", name)
        if not isinstance(artefact, str) or not artefact:
            raise GridError(source, f"{key}.artefact", "the name the producer registers its artefact under")
        match = spec.get("match") or []
        if isinstance(match, str):
            match = [match]
        where = spec.get("where") or {}
        if not isinstance(match, list) or not isinstance(where, dict):
            raise GridError(source, key, "match is a list of keys, where a mapping")
        out.append(_NeedDecl(name, spec["grid"], match, where, artefact))
    return out
