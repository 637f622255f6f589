"""The command-line tools, installed as console scripts (pyproject's ``[project.scripts]``):

- ``uvs-compare``: the agent comparison study (:mod:`agents.cli.compare`);
- ``uvs-train``: train the learned baseline (:mod:`agents.cli.train`, the ``rl`` extra);
- ``uvs-record``: record an episode as a video (:mod:`agents.cli.record`, the ``video`` extra);
- ``uvs-bench``: the speed benchmark (:mod:`agents.cli.bench`).

From a clone, ``python scripts/compare_agents.py`` (``train_baseline.py``, ``record.py``,
``benchmark.py``) runs the same code. Each ``main(argv=None)`` returns the exit code.
"""

import os

# Headless rendering unless the user chose a back-end; this runs before any of the tools
# imports mujoco (`import agents` does not), which reads MUJOCO_GL once, at its import.
os.environ.setdefault("MUJOCO_GL", "egl")
