"""The speed benchmark: ``uvs-bench`` once installed; the code is
:mod:`agents.cli.bench`."""

import sys

from agents.cli.bench import *  # noqa: F403  (its names, for those who load this file)
from agents.cli.bench import main

if __name__ == "__main__":
    sys.exit(main())
