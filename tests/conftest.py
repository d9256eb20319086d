"""Shared pytest configuration. Fixtures for one area live in their own module, imported here."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # tests/ helper modules
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: rpp, jobs, analysis

import torch  # noqa: E402

from jobs_fixtures import db_url, jq  # noqa: E402,F401  (orchestrator tests: tests/test_jobs_*.py)

# One thread for the test process, whichever files are collected: the tests' tensors are small (a second
# thread measured no faster on a quiet 2-core machine), and beside busy processes two threads spin-wait
# (the windy pendulum's learning test: 17 s quiet, 26 s on one thread beside two workers, 128 s on two).
torch.set_num_threads(1)
