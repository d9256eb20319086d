"""Run one experiment without a database: ``python -m rpp.experiments NAME --cfg key=value ...``.

Without NAME, lists the registered experiments; ``NAME --params`` lists NAME's parameters (type,
default, help) without running it."""
from __future__ import annotations

import argparse
import json
import sys


from . import REGISTRY, PrintLogger, ValidationError, get, yamlconf


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rpp.experiments", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("name", nargs="?", help="experiment name (omit to list them)")
    ap.add_argument("--cfg", nargs="*", default=[], metavar="KEY=VALUE", help="parameters (values parsed as YAML)")
    ap.add_argument("--params", action="store_true", help="list the experiment's parameters and exit")
    ap.add_argument("--dir", default=None, help="checkpoint directory (default: a fresh temporary one)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--every", type=int, default=1, help="print every k-th step")
    ap.add_argument("--threads", type=int, metavar="N",
                    help="torch CPU threads; a worker's job is reproduced bit for bit with the thread count "
                         "recorded in its provenance, on the same kind of CPU and libraries (default: "
                         "torch's choice)")
    args = ap.parse_args(argv)
    if args.name is None:
        for name in REGISTRY:
            exp = REGISTRY[name]
            print(f"{name:20s} {exp.doc}")
        return 0
    try:
        exp = get(args.name)
    except KeyError as e:
        ap.error(e.args[0])
    if args.params:
        print_params(exp)
        return 0
    cfg = {}
    for item in args.cfg:
        key, sep, value = item.partition("=")
        if not sep:
            ap.error(f"--cfg expects KEY=VALUE, got {item!r}")
        try:
            cfg[key] = yamlconf.load(value)
        except Exception as e:  # noqa: BLE001 - yaml errors, alias bombs: one line
            ap.error(f"--cfg {key}: cannot parse the value ({type(e).__name__})")
    try:
        cfg = exp.validate(cfg)
    except ValidationError as e:
        ap.error(str(e))
    import torch

    try:
        device = torch.device(args.device)
    except RuntimeError:
        ap.error(f"--device {args.device!r}: not a torch device (cpu, cuda, cuda:1, ...)")
    if device.type == "cuda" and not torch.cuda.is_available():
        ap.error(f"--device {args.device}: CUDA is not available here")
    if args.threads is not None:
        if args.threads < 1:
            ap.error("--threads must be >= 1")
        torch.set_num_threads(args.threads)
    log = PrintLogger(args.dir, device=args.device, allow_nan=exp.allow_nan, every=args.every)
    summary = exp.run(cfg, log)
    print(json.dumps(summary, default=str))
    return 0


def print_params(exp) -> None:
    """One line per parameter: name, type, default (``required`` if none), choices or bound, help."""
    from .experiment import Param

    params = {"seed": Param("int", 0, "the job's seed (every grid sets it)"), **exp.params}
    width = max(len(n) for n in params)
    print(f"{exp.name}: {exp.doc}")
    for name, p in params.items():
        default = "required" if p.default is Param.REQUIRED else json.dumps(p.default, default=str)
        extra = f" choices {'|'.join(map(str, p.choices))}" if p.choices else ""
        extra += f" >= {p.min:g}" if p.min is not None else ""
        print(f"  {name:{width}s}  {p.type:5s}  {default:>12s}{extra}  {p.help}")


if __name__ == "__main__":
    sys.exit(main())
