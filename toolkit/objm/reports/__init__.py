"""Reports over run directories: collect ``results.json`` files, merge shards, tabulate
beside the paper's figures, and plot (``objm report``).

Submodules, imported when used (matplotlib only by :mod:`objm.reports.plots` when it draws):

* :mod:`objm.reports.collect` — find runs, validate their results, merge shards;
* :mod:`objm.reports.table` — the matchers × settings table and its Markdown, CSV and JSON;
* :mod:`objm.reports.paper` — the paper's Tables I–III (shipped ``paper_tables.yaml``);
* :mod:`objm.reports.plots` — PNGs: deterioration curves, heat maps, matches, confusion
  (with :mod:`objm.reports.deterioration`, :mod:`objm.reports.figures` — the Agg canvas, PNG
  writes, the random-weights label — and :mod:`objm.reports.plot_marks`, what plots write on
  themselves as plain data).
"""

from __future__ import annotations

__all__ = ["collect", "table", "paper", "plots"]
