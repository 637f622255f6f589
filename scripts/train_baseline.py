"""Train the learned baseline: ``uvs-train`` once installed; the code is
:mod:`agents.cli.train`."""

import sys

from agents.cli.train import *  # noqa: F403  (its names, for those who load this file)
from agents.cli.train import main

if __name__ == "__main__":
    sys.exit(main())
