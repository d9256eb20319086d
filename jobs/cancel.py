"""Cancel queued and running jobs: ``python -m jobs.cancel --grid NAME`` or job ids."""
from .manage import run

if __name__ == "__main__":
    run("cancel")
