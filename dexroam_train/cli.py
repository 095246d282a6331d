"""Command-line plumbing shared by `python -m dexroam_train.export` and `... .serve`: a bad
command line is one clear line on stderr and exit status 2, never a traceback."""

from __future__ import annotations

import argparse
import sys
from typing import NoReturn

USAGE_ERROR = 2


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage error is a single line (`prog: error: ... (see --help)`)."""

    def error(self, message: str) -> NoReturn:
        fail(f"{self.prog}: error: {message} (see --help)")


def fail(line: str) -> NoReturn:
    print(line.replace("\n", " "), file=sys.stderr, flush=True)
    raise SystemExit(USAGE_ERROR)
