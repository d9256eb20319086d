"""Name -> experiment, importing each experiment's module on first use."""
from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Iterator

from .experiment import Experiment

# name -> module defining EXPERIMENT. Add a paper experiment here.
_MODULES: dict[str, str] = {
    "selftest": "rpp.experiments.selftest",
    "inertia": "rpp.experiments.inertia",
    "windy_pendulum": "rpp.experiments.windy_pendulum",
    "mujoco_sac": "rpp.experiments.mujoco_sac",
    "mujoco_transition": "rpp.experiments.mujoco_transition",
    "uci": "rpp.experiments.uci",
    "cifar10": "rpp.experiments.images",
}


class _Registry(Mapping):
    def __init__(self):
        self._loaded: dict[str, Experiment] = {}

    def __getitem__(self, name: str) -> Experiment:
        if name not in self._loaded:
            plugins = _plugins()
            if name in plugins:  # a user's experiment, declared as an entry point (see register_plugin)
                exp = plugins[name].load()
                if not isinstance(exp, Experiment):
                    raise KeyError(name)
                self._loaded[name] = exp
                return exp
            if name not in _MODULES:  # never import a module named by a grid file: only declared ones
                raise KeyError(name)
            exp = importlib.import_module(_MODULES[name]).EXPERIMENT
            if exp.name != name:
                raise RuntimeError(f"{_MODULES[name]} defines experiment {exp.name!r}, registered as {name!r}")
            self._loaded[name] = exp
        return self._loaded[name]

    def __iter__(self) -> Iterator[str]:
        return iter(sorted(set(_MODULES) | set(self._loaded) | set(_plugins())))

    def __len__(self) -> int:
        return len(set(_MODULES) | set(self._loaded) | set(_plugins()))

    def __contains__(self, name) -> bool:
        return name in _MODULES or name in self._loaded or name in _plugins()


ENTRY_POINT_GROUP = "rpp.experiments"


def _plugins() -> dict:
    """Experiments other packages declare in their metadata::

        [project.entry-points."rpp.experiments"]
        my_task = "my_package.my_module:EXPERIMENT"
    """
    from importlib.metadata import entry_points

    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


REGISTRY = _Registry()


def register(experiment: Experiment) -> Experiment:
    """Add an experiment defined outside this package (e.g. in a user's module)."""
    REGISTRY._loaded[experiment.name] = experiment
    return experiment


def get(name: str) -> Experiment:
    """The experiment called ``name``; KeyError lists the known names."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown experiment {name!r}; known: {', '.join(REGISTRY)}") from None
