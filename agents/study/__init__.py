"""The agent comparison study of ``scripts/compare_agents.py``: thesis chapter 5, and beyond.

``plan`` loads and checks plan files (TOML) that say which episodes run (the default study is
``default_plan.toml``; docs/extending.md), ``execute`` runs them (on ``workers``, processes a
crash costs one episode, or on Ray), ``checkpoint`` appends each finished episode to the
output folder (``--resume``), ``thesis`` holds the thesis's numbers (data, with their tables),
``summary`` turns episodes into table rows, ``report`` writes the Markdown report, ``figures``
the figures, and the script ``summary.json``.
"""
