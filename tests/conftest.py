"""Shared pytest configuration. Fixtures for one area live in their own module, imported here."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # tests/ helper modules
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: rpp, jobs, analysis

from jobs_fixtures import db_url, jq  # noqa: E402,F401  (orchestrator tests: tests/test_jobs_*.py)
