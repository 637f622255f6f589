"""The agent comparison study (thesis chapter 5 and beyond): ``uvs-compare`` once installed;
the code is :mod:`agents.cli.compare`."""

import sys

from agents.cli.compare import *  # noqa: F403  (its names, for those who load this file)
from agents.cli.compare import main

if __name__ == "__main__":
    sys.exit(main())
