"""Paper experiments behind one contract: ``run(cfg, log) -> summary``.

Every experiment is an :class:`Experiment`: a name, a parameter schema and a
``run(cfg, log)`` function. ``REGISTRY`` maps names to experiments; it imports an
experiment's module only when that experiment is looked up, so validating a grid
does not pay for torch or MuJoCo start-up.

The ``log`` object passed to ``run`` (see :class:`Logger`)::

    log.log(step, **scalars)      # buffered per-step metrics
    log.checkpoint_dir            # a directory private to this job (resume if not empty)
    log.save_checkpoint(state)    # flush metrics, then write state atomically
    log.load_checkpoint()         # the last saved state, or None
    log.should_stop()             # True when the worker was asked to stop
    log.artefact(name, path)      # register a file other jobs may need
    log.device                    # "cpu" or "cuda:0": where to put tensors

Another run's checkpoint is read, changing nothing in its folder, with ``read_checkpoint(dir)``.
Run one without a database: ``python -m rpp.experiments NAME --cfg key=value ...``.
"""
from __future__ import annotations

from .experiment import Experiment, Param, ValidationError
from .logger import Interrupted, Logger, PrintLogger, read_checkpoint
from .registry import REGISTRY, get, register

__all__ = [
    "Experiment",
    "Param",
    "ValidationError",
    "Logger",
    "PrintLogger",
    "Interrupted",
    "read_checkpoint",
    "REGISTRY",
    "get",
    "register",
]
