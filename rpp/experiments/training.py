"""The minibatch training loop the supervised experiments share: MAP objective, periodic test
evaluation, checkpoints, resume and stop requests (the experiment contract)."""
from __future__ import annotations

from typing import Any, Callable


def make_optimizer(params: Any, cfg: dict, model: Any = None) -> Any:
    """The Adam of ``cfg["optimizer"]`` at ``cfg["lr"]``: torch's (``adam``, the default), objax's
    (``objax_adam``, :class:`rpp.optim.ObjaxAdam`), or either with the equivariant layers' moments on
    their dense weight entries as the original's full projected matrices had them (``adam_dense``,
    ``objax_adam_dense``: :class:`rpp.optim.ProjectedAdam` over ``model``'s layers)."""
    import torch

    name = cfg.get("optimizer", "adam")
    if name.endswith("_dense"):
        from rpp.optim import ProjectedAdam, projected_bases

        if model is None:
            raise ValueError(f"optimizer {name!r} needs the model (make_optimizer(params, cfg, model))")
        return ProjectedAdam(params, projected_bases(model), lr=cfg["lr"], objax=name == "objax_adam_dense")
    if name == "objax_adam":
        from rpp.optim import ObjaxAdam

        return ObjaxAdam(params, lr=cfg["lr"])
    return torch.optim.Adam(params, lr=cfg["lr"])


def train_map(model: Any, opt: Any, n: int, cfg: dict, log: Any,
              batch_mse: Callable[[Any], Any], test_mse: Callable[[], "float | dict[str, float]"],
              train_key: str = "train_mse", lr_factor: Callable[[int], float] | None = None) -> bool:
    """Train ``cfg["epochs"]`` passes of minibatches of ``cfg["batch_size"]`` over ``n`` examples on
    ``batch_mse(indices) + model.prior_penalty() / n``, logging ``train_mse`` and ``loss`` per step
    and ``test_mse`` every ``cfg["eval_every"]`` epochs (or every metric of the dict ``test_mse()``
    returns), checkpointing every ``cfg["checkpoint_every"]``. ``train_key`` names the logged batch loss;
    ``lr_factor(epoch)`` scales the optimiser's initial learning rates for that epoch (a schedule that is
    a function of the epoch alone, so a resumed run follows it exactly).

    Resumes from the job's checkpoint. Returns True when every epoch ran, False when the logger
    asked to stop (then the state is checkpointed and the caller returns ``{}``).
    """
    import torch

    device = next(model.parameters()).device
    bs = min(cfg["batch_size"], n)
    steps_per_epoch = (n + bs - 1) // bs
    log.set_total(cfg["epochs"] * steps_per_epoch)

    def state(epoch: int) -> dict:
        return {"model": model.state_dict(), "opt": opt.state_dict(), "rng": torch.get_rng_state(), "epoch": epoch}

    start = 0
    saved = log.load_checkpoint()
    if saved is not None:
        model.load_state_dict(saved["model"])
        opt.load_state_dict(saved["opt"])
        torch.set_rng_state(saved["rng"])
        start = saved["epoch"]
    step = start * steps_per_epoch - 1
    base_lrs = [g.get("initial_lr", g["lr"]) for g in opt.param_groups]
    if lr_factor is not None:  # kept in the optimiser's state, so a resumed run scales the same rates
        for g, lr in zip(opt.param_groups, base_lrs):
            g["initial_lr"] = lr
    for epoch in range(start, cfg["epochs"]):
        if lr_factor is not None:
            for g, lr in zip(opt.param_groups, base_lrs):
                g["lr"] = lr * lr_factor(epoch)
        if log.should_stop():
            log.save_checkpoint(state(epoch))
            return False
        perm = torch.randperm(n, device=device)
        for i in range(steps_per_epoch):
            err = batch_mse(perm[i * bs:(i + 1) * bs])
            loss = err + model.prior_penalty() / n
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            step = epoch * steps_per_epoch + i
            log.log(step, **{train_key: err.item()}, loss=loss.item())
        if (epoch + 1) % cfg["eval_every"] == 0 or epoch + 1 == cfg["epochs"]:
            res = test_mse()
            log.log(step, **(res if isinstance(res, dict) else {"test_mse": res}))
        if cfg["checkpoint_every"] and (epoch + 1) % cfg["checkpoint_every"] == 0:
            log.save_checkpoint(state(epoch + 1))
    return True
