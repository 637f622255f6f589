"""The agent comparison study of ``scripts/compare_agents.py``: thesis chapter 5, and beyond.

``plan`` says which episodes run, ``thesis`` holds the thesis's numbers (data, with their
tables), ``summary`` turns episodes into table rows, ``report`` writes the Markdown report,
the figures and ``summary.json``.
"""
