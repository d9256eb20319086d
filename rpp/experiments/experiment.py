"""An experiment: a parameter schema plus a ``run(cfg, log)`` function."""
from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping

_TYPES: dict[str, tuple[type, ...]] = {
    "int": (int,),
    "float": (int, float),
    "str": (str,),
    "bool": (bool,),
    "list": (list, tuple),
    "dict": (dict,),
    "path": (str,),
}


class ValidationError(ValueError):
    """A job configuration does not fit its experiment's schema.

    ``key`` names the offending parameter so that callers can point at the
    place in a grid file that set it.
    """

    def __init__(self, key: str | None, message: str):
        super().__init__(f"{key}: {message}" if key else message)
        self.key = key
        self.message = message


def _short(value: Any, limit: int = 80) -> str:
    """``repr(value)`` cut to about ``limit`` characters (error messages quote values, never megabytes)."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


@dataclass(frozen=True)
class Param:
    """One parameter of an experiment.

    Args:
        type: one of ``int float str bool list dict path``.
        default: value used when a job does not set it; ``Param.REQUIRED`` if it must be set.
        help: one line for ``--help`` and error messages.
        choices: allowed values, if the parameter is categorical.
        min: inclusive lower bound for numbers.
        since: for a parameter added after jobs were run without it (the version that added it): at
            its default it is left out of a job's identity (:meth:`Experiment.identity`), so those
            jobs keep their hashes and a resubmitted grid still finds them done.
    """

    type: str
    default: Any = None
    help: str = ""
    choices: tuple | None = None
    min: float | None = None
    since: str | None = None

    REQUIRED = object()

    def __post_init__(self):
        if self.type not in _TYPES:
            raise TypeError(f"unknown parameter type {self.type!r}; use one of {sorted(_TYPES)}")

    def check(self, key: str, value: Any) -> Any:
        """Return ``value`` converted to this parameter's type, or raise ValidationError."""
        if value is None and self.default is None:
            return None  # optional parameter left unset
        ok = isinstance(value, _TYPES[self.type])
        if self.type in ("int", "float") and isinstance(value, bool):
            ok = False
        if not ok:
            raise ValidationError(key, f"expected {self.type}, got {type(value).__name__} {_short(value)}")
        if self.type == "float":
            value = float(value)
            if not math.isfinite(value):
                raise ValidationError(key, f"must be finite, got {value!r}")
        if self.type == "list":
            value = list(value)
        if self.choices is not None and value not in self.choices:
            raise ValidationError(key, f"{_short(value)} is not one of {list(self.choices)}")
        if self.min is not None and value < self.min:
            raise ValidationError(key, f"must be >= {self.min}, got {_short(value)}")
        if self.type == "int" and not -(2**63) <= value < 2**63:
            raise ValidationError(key, f"does not fit a 64-bit integer: {_short(value)}")
        return value


@dataclass
class Experiment:
    """A named experiment.

    Args:
        name: the REGISTRY key and the grid files' ``experiment:`` value.
        params: parameter name -> :class:`Param`. ``seed`` is always accepted.
        run: ``run(cfg, log) -> dict`` of summary metrics.
        allow_nan: metric keys that may legitimately be NaN (everything else NaN fails the job).
        doc: one-line description.
        check: ``check(cfg)`` on a validated config, raising ``OSError`` or ``ValueError`` with one line
            (e.g. a data set that is not on this machine): a grid fails at submit instead of in a worker.
        check_key: the parameter a failed ``check`` is reported against.
    """

    name: str
    params: dict[str, Param]
    run: Callable[[dict, Any], dict | None]
    allow_nan: frozenset[str] = field(default_factory=frozenset)
    doc: str = ""
    check: Callable[[dict], None] | None = None
    check_key: str | None = None

    def identity(self, cfg: Mapping[str, Any]) -> dict[str, Any]:
        """The part of a validated config that names the job (what its hash is computed from): all of
        it, less the parameters added later (``Param.since``) that are at their defaults."""
        return {k: v for k, v in cfg.items()
                if not (k in self.params and self.params[k].since and v == self.params[k].default)}

    def complete(self, cfg: Mapping[str, Any]) -> dict[str, Any]:
        """``cfg`` with the parameters added after it was submitted (``Param.since``) at their defaults,
        which give the behaviour it was submitted under: what a worker runs a stored config as."""
        return {**{k: p.default for k, p in self.params.items() if p.since and k not in cfg}, **cfg}

    def validate(self, cfg: Mapping[str, Any], pending: Iterable[str] = ()) -> dict[str, Any]:
        """Return the full config (defaults filled in), or raise ValidationError naming the key.

        ``pending`` parameters are filled in later (a grid's ``needs``, at claim time): they must
        exist and are left as None, even when required.
        """
        pending = set(pending)
        params = dict(self.params)
        params.setdefault("seed", Param("int", 0, "random seed"))
        out: dict[str, Any] = {}
        for key, value in cfg.items():
            if key not in params:
                near = difflib.get_close_matches(key, list(params), n=1)
                hint = f" (did you mean {near[0]!r}?)" if near else ""
                raise ValidationError(key, f"unknown parameter of experiment {self.name!r}{hint}")
            out[key] = None if key in pending else params[key].check(key, value)
        for key in pending - set(out):
            if key not in params:
                raise ValidationError(key, f"unknown parameter of experiment {self.name!r}")
            out[key] = None
        for key, p in params.items():
            if key not in out:
                if p.default is Param.REQUIRED:
                    raise ValidationError(key, f"required parameter of experiment {self.name!r} is not set")
                out[key] = p.default
        out = {k: out[k] for k in sorted(out)}
        if self.check is not None and not pending:
            try:
                self.check(out)
            except (OSError, ValueError) as e:
                raise ValidationError(self.check_key, str(e)) from None
        return out
