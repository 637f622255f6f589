"""Record one episode of an agent as a video: ``uvs-record`` once installed; the code is
:mod:`agents.cli.record`."""

import sys

from agents.cli.record import *  # noqa: F403  (its names, for those who load this file)
from agents.cli.record import main

if __name__ == "__main__":
    sys.exit(main())
