"""Re-queue failed or cancelled jobs: ``python -m jobs.requeue --grid NAME`` or job ids."""
from .manage import run

if __name__ == "__main__":
    run("requeue")
