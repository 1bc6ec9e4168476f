"""Benchmarks run by ``python -m lfd bench WHAT``: each module has ``run(quick)`` and ``format_table(rows)``."""
