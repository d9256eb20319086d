"""Parameter schemas shared by the experiments: one declaration per concern, composed by each experiment.

``train_map`` reads the training loop's keys, ``build_model`` the model's and the priors'; an experiment
states only its defaults::

    params = {**training_params(epochs=500, eval_every=10), **model_params(ch=384),
              **prior_params(equiv=1e6, basic=1e-5), "group": group_param("O3", ("O3", "SO3")), ...}

The names and defaults are what jobs' configs (and their hashes) hold, so an experiment keeps its
defaults when it moves onto these.
"""
from __future__ import annotations

from .experiment import Param
from .models import MODELS


def training_params(epochs: int, eval_every: int, checkpoint_every: int = 50, batch_size: int = 500,
                    lr: float = 3e-3) -> dict[str, Param]:
    """What :func:`rpp.experiments.training.train_map` reads: epochs, minibatches, Adam, evaluation, checkpoints."""
    return {
        "epochs": Param("int", epochs, "passes over the training set", min=1),
        "batch_size": Param("int", batch_size, "minibatch size", min=1),
        "lr": Param("float", lr, "Adam learning rate", min=0),
        "eval_every": Param("int", eval_every, "epochs between test evaluations", min=1),
        "checkpoint_every": Param("int", checkpoint_every, "epochs between checkpoints (0: never)", min=0),
    }


def optimizer_param() -> dict[str, Param]:
    """Which Adam :func:`rpp.experiments.training.make_optimizer` builds (added after jobs ran with torch's)."""
    return {"optimizer": Param("str", "adam", "adam: torch's Adam; objax_adam: objax's, as the original "
                               "code trained (eps inside the square root: rpp.optim.ObjaxAdam); adam_dense, "
                               "objax_adam_dense: the same with the equivariant layers' Adam moments on their "
                               "dense weight entries, as the original's full projected matrices "
                               "(rpp.optim.ProjectedAdam)",
                               choices=("adam", "objax_adam", "adam_dense", "objax_adam_dense"), since="0.5")}


def model_params(model: str = "rpp", ch: int = 384, num_layers: int = 3, help: str = "network") -> dict[str, Param]:
    """What :func:`rpp.experiments.models.build_model` reads for the architecture."""
    return {
        "model": Param("str", model, help, choices=MODELS),
        "ch": Param("int", ch, "hidden channels", min=1),
        "num_layers": Param("int", num_layers, "hidden layers", min=1),
    }


def prior_params(equiv: float, basic: float) -> dict[str, Param]:
    """RPP's two prior variances (``build_model`` passes them to RPP models only)."""
    return {
        "equiv_prior_var": Param("float", equiv, "RPP: prior variance of the equivariant path", min=0),
        "basic_prior_var": Param("float", basic, "RPP: prior variance of the free path", min=0),
    }


def group_param(default: str, choices: tuple[str, ...]) -> Param:
    """A group by its name in :data:`rpp.groups.BY_NAME` (``run`` builds it with :func:`rpp.groups.by_name`)."""
    from rpp.groups import BY_NAME

    unknown = [c for c in choices if c not in BY_NAME]
    if unknown:
        raise ValueError(f"groups {unknown} are not in rpp.groups.BY_NAME")
    return Param("str", default, "symmetry group of EMLP / RPP", choices=choices)
