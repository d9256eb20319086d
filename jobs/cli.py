"""Shared pieces of the command-line tools: the --db option and error handling."""
from __future__ import annotations

import argparse
import sys
from typing import Callable

import sqlalchemy as sa

from .db import (BadDatabaseURL, DamagedDatabase, DatabaseError, NewerDatabase, NoDatabase, damaged_message,
                 is_damaged)


def parser(prog: str, description: str) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=f"python -m {prog}", description=description,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--db", metavar="URL",
                    help="database URL (default: $JOBS_DB, else sqlite:///results.db); a bare path means SQLite")
    return ap


def int32(text: str) -> int:
    """argparse type: an integer that fits the 32-bit priority column."""
    from .grid import INT32
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if not INT32[0] <= v <= INT32[1]:
        raise argparse.ArgumentTypeError(f"must fit a 32-bit integer, got {v}")
    return v


def run(prog: str, main: Callable[[], int]) -> None:
    """Run ``main`` and exit with its status; known errors become one line on stderr."""
    try:
        code = main()
    except (NoDatabase, BadDatabaseURL, DamagedDatabase, NewerDatabase) as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        code = 2
    except DatabaseError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        code = 1
    except sa.exc.SQLAlchemyError as e:
        orig = getattr(e, "orig", None) or e
        if is_damaged(e):  # found past the start-up check (a page only this query read)
            print(f"{prog}: error: {damaged_message(_database_of(e), e)}", file=sys.stderr)
            code = 2
        else:
            print(f"{prog}: database error: {str(orig).strip().splitlines()[0]}", file=sys.stderr)
            code = 1
    except KeyboardInterrupt:
        code = 130
    except BrokenPipeError:
        code = 0
    sys.exit(code)


def _database_of(e: BaseException) -> str:
    from .db import _ENGINES, _where

    engines = list(_ENGINES.values())
    return _where(engines[-1]) if engines else "in use"
