"""Change the priority of unfinished jobs: ``python -m jobs.prioritize --priority N --grid NAME`` or job ids."""
from .manage import run

if __name__ == "__main__":
    run("prioritize")
