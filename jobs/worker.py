"""Run queued jobs on this machine's GPUs or CPUs.

One process per slot: ``--devices auto`` takes every visible GPU (one slot
each), else ``--workers`` CPU slots with the cores split between them. Each GPU
slot sees only its GPU (CUDA_VISIBLE_DEVICES is set before torch starts).

Examples:
  python -m jobs.worker                      # all GPUs, or one CPU slot, forever
  python -m jobs.worker --workers 2 --until-empty
  python -m jobs.worker --devices cuda:0,cuda:1 --db postgresql://host/db
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from . import cli
from .db import check_integrity, engine, resolve_url


def visible_gpus() -> list[str]:
    """GPUs this machine shows, without importing torch (nvidia-smi, then CUDA_VISIBLE_DEVICES)."""
    env = os.environ.get("CUDA_VISIBLE_DEVICES")
    if env is not None:
        return [f"cuda:{d.strip()}" for d in env.split(",") if d.strip() and d.strip() != "-1"]
    try:
        out = subprocess.run(["nvidia-smi", "--query-gpu=index", "--format=csv,noheader"],
                             capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.TimeoutExpired):
        return []
    return [f"cuda:{line.strip()}" for line in out.stdout.splitlines() if line.strip().isdigit()]


def plan_slots(devices: str, workers: int | None, threads: int | None = None) -> list[tuple[str, dict[str, str]]]:
    """(device, extra environment) per slot; CPU slots share the cores unless ``threads`` is given."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    if devices == "auto":
        gpus = visible_gpus()
        names = gpus * (workers or 1) if gpus else ["cpu"] * (workers or 1)
    else:
        names = [d.strip() for d in devices.split(",") if d.strip()]
        for d in names:
            if d != "cpu" and not (d.startswith("cuda:") and d[5:].isdigit()):
                raise ValueError(f"--devices: {d!r} is not cpu or cuda:N")
        wanted = [d for d in names if d != "cpu"]
        if wanted:
            gpus = visible_gpus()
            missing = [d for d in wanted if d not in gpus]
            if missing:
                raise ValueError(f"--devices: no {', '.join(missing)} on this machine (visible GPUs: "
                                 f"{', '.join(gpus) or 'none'})")
        if workers and len(names) == 1:
            names = names * workers
    n_cpu = sum(d == "cpu" for d in names)
    threads = str(threads or max(1, cores // max(1, n_cpu)))
    slots = []
    for d in names:
        env = {"OMP_NUM_THREADS": threads, "MKL_NUM_THREADS": threads, "RPP_THREADS": threads} if d == "cpu" else {
            "CUDA_VISIBLE_DEVICES": d.split(":")[1], "OMP_NUM_THREADS": str(max(1, cores // len(names)))}
        if d == "cpu":
            env["CUDA_VISIBLE_DEVICES"] = ""
        slots.append((d, env))
    return slots


def main() -> int:
    ap = cli.parser("jobs.worker", __doc__)
    ap.add_argument("--devices", default="auto", help="auto, cpu, or a list like cuda:0,cuda:1 (default: auto)")
    ap.add_argument("--workers", type=int, help="slots per device list (CPU default: 1)")
    ap.add_argument("--threads", type=int, metavar="N",
                    help="torch threads per CPU slot (default: the cores divided among the CPU slots); "
                         "recorded with each job, since results depend on it")
    ap.add_argument("--until-empty", action="store_true", help="exit once no job is queued or running")
    ap.add_argument("--max-jobs", type=int, metavar="K", help="each slot exits after K jobs")
    ap.add_argument("--lease", type=float, default=60.0, metavar="S",
                    help="seconds without a heartbeat before another worker may take a job over (default 60)")
    ap.add_argument("--runs-dir", default=os.environ.get("JOBS_RUNS_DIR", "runs"),
                    help="checkpoints and artefacts go to RUNS_DIR/DB_ID/JOB_ID (default: $JOBS_RUNS_DIR or runs; "
                         "DB_ID names the database); "
                         "share it between machines for resuming elsewhere")
    ap.add_argument("--poll", type=float, default=1.0, help="seconds between claims when idle")
    ap.add_argument("--progress", choices=["auto", "on", "off"], default="auto",
                    help="progress bars (auto: only on a terminal)")
    args = ap.parse_args()
    if args.workers is not None and args.workers < 1:
        ap.error("--workers must be >= 1")
    if args.max_jobs is not None and args.max_jobs < 1:
        ap.error("--max-jobs must be >= 1")
    if args.threads is not None and args.threads < 1:
        ap.error("--threads must be >= 1")
    if args.lease <= 0:
        ap.error("--lease must be > 0")
    if args.poll <= 0:
        ap.error("--poll must be > 0")
    try:
        slots = plan_slots(args.devices, args.workers, args.threads)
    except ValueError as e:
        ap.error(str(e))
    url = resolve_url(args.db)
    check_integrity(engine(url))  # fail fast, with one line, if the database is unusable or damaged
    def start(i: int) -> subprocess.Popen:
        device, env = slots[i]
        # the URL (it may hold a password) goes through the environment, which only this user can
        # read (/proc/PID/environ), never argv, which everyone can (ps)
        cmd = [sys.executable, "-m", "jobs.slot", "--device", device, "--lease", str(args.lease),
               "--runs-dir", args.runs_dir, "--poll", str(args.poll), "--index", str(i),
               "--progress", args.progress]
        if args.until_empty:
            cmd.append("--until-empty")
        if args.max_jobs:
            cmd += ["--max-jobs", str(args.max_jobs)]
        return subprocess.Popen(cmd, env={**os.environ, **env, "JOBS_DB": url})

    procs = [start(i) for i in range(len(slots))]
    if not sys.stderr.isatty() and args.progress != "on":
        print(f"jobs.worker: {len(procs)} slot(s) on {', '.join(d for d, _ in slots)}", file=sys.stderr, flush=True)
    stopping = False

    def _forward(signum, _frame):
        nonlocal stopping
        stopping = True
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)  # a terminal already sent SIGINT to the slots

    signal.signal(signal.SIGTERM, _forward)
    signal.signal(signal.SIGINT, _forward)
    return _supervise(procs, start, lambda: stopping, lambda pid: _ran_a_job(url, pid))


def _ran_a_job(url: str, pid: int) -> bool:
    """Whether the slot process ``pid`` of this host claimed a job (then its death was the job's)."""
    import socket

    import sqlalchemy as sa

    from .db import jobs, read

    try:
        with read(engine(url)) as conn:
            return conn.execute(sa.select(jobs.c.id).where(jobs.c.worker == f"{socket.gethostname()}:{pid}")
                                .limit(1)).first() is not None
    except Exception:  # noqa: BLE001 - the database is down: count it as a job's death, keep trying
        return True


MAX_QUICK_DEATHS = 5  # a slot that dies this many times in a row within QUICK_S of starting is broken
QUICK_S = 30.0


def _supervise(procs: list[subprocess.Popen], start, stopping, ran_a_job=lambda pid: False) -> int:
    """Wait for the slots; restart one that died (e.g. a job crashed the interpreter) unless stopping.

    The dead slot's job is not lost: its lease expires and a slot takes it over as the next attempt,
    and the job's own ``max_attempts`` caps how often a crashing job is retried. A slot is given up
    only when it keeps dying right after starting (it cannot even claim: a broken install, say),
    with a line that says so.
    """
    quick = [0] * len(procs)
    started = [time.monotonic()] * len(procs)
    codes: list[int | None] = [None] * len(procs)
    while None in codes:
        time.sleep(0.2)
        for i, p in enumerate(procs):
            if codes[i] is not None or (rc := p.poll()) is None:
                continue
            died = rc not in (0, -signal.SIGTERM, -signal.SIGINT)
            if rc == 3:  # the slot saw its database deleted, replaced or damaged (jobs.slot said which)
                print(f"jobs.worker: slot {i} stopped: its database was deleted, replaced or damaged; "
                      "not restarting it", file=sys.stderr, flush=True)
                codes[i] = rc
                continue
            broken = time.monotonic() - started[i] < QUICK_S and not ran_a_job(p.pid)
            quick[i] = quick[i] + 1 if broken else 0
            if died and not stopping() and quick[i] < MAX_QUICK_DEATHS:
                print(f"jobs.worker: slot {i} exited with status {rc}; restarting it", file=sys.stderr, flush=True)
                procs[i], started[i] = start(i), time.monotonic()
            else:
                if died and not stopping():
                    print(f"jobs.worker: slot {i} died {quick[i]} times in a row within {QUICK_S:.0f} s of "
                          f"starting (last status {rc}); giving it up: run python -m jobs.slot to see why",
                          file=sys.stderr, flush=True)
                codes[i] = rc
    return 1 if any(c not in (0, -signal.SIGTERM, -signal.SIGINT) for c in codes) else 0


if __name__ == "__main__":
    cli.run("jobs.worker", main)
