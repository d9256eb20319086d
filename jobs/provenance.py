"""What reproduces a job: code version, library versions, threads, device and CPU, recorded with it."""
from __future__ import annotations

import functools
import os
import platform
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


@functools.cache
def git_state() -> tuple[str | None, bool | None]:
    """(commit, dirty) of the checkout this code runs from; (None, None) outside a git checkout."""
    try:
        commit = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True,
                                timeout=10)
        if commit.returncode != 0:
            return None, None
        status = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "--untracked-files=no"],
                                capture_output=True, text=True, timeout=10)
        return commit.stdout.strip(), bool(status.stdout.strip())
    except (OSError, subprocess.TimeoutExpired):
        return None, None


@functools.cache
def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def record(device: str, threads: int | None) -> dict:
    """The reproducibility record of a job run here on ``device`` with ``threads`` CPU threads."""
    from importlib.metadata import PackageNotFoundError, version

    def ver(pkg: str) -> str | None:
        try:
            return version(pkg)
        except PackageNotFoundError:
            return None

    commit, dirty = git_state()
    rec = {"rpp": ver("rpp"), "git_commit": commit, "git_dirty": dirty, "torch": ver("torch"),
           "python": platform.python_version(), "threads": threads, "device": device, "cpu": cpu_model(),
           "host": platform.node(),
           # the numerics below torch: a rerun on another CPU or with another simulator build is a
           # different run (Hopper SAC moved from 1678 to 2780 on an AMD EPYC with mujoco 4.1.0)
           "libs": {p: v for p in ("numpy", "mujoco", "gymnasium") if (v := ver(p)) is not None}}
    if device.startswith("cuda"):
        try:
            import torch

            rec["gpu"] = torch.cuda.get_device_name(0)
        except Exception:  # noqa: BLE001 - the record must never fail a job
            rec["gpu"] = None
    return rec


def pin_threads(threads: int | None) -> int:
    """Set torch's intra-op thread count (results depend on it); returns the count in effect."""
    import torch

    if threads:
        torch.set_num_threads(int(threads))
    return torch.get_num_threads()


def default_threads() -> int | None:
    value = os.environ.get("RPP_THREADS") or os.environ.get("OMP_NUM_THREADS")
    return int(value) if value and value.isdigit() and int(value) > 0 else None
