"""Reports of runs: per-segment statistics, the printed summary, plots.

The report reads recordings and run folders; it does not build or drive a
run (that is :mod:`ratetable.compose`).  Stable names: :func:`summarise`,
:func:`segment_stats`, :func:`format_summary`.  See docs/closed_loop.md for
the run-folder format.
"""

from ratetable.report.summary import format_summary, segment_stats, summarise

__all__ = ["summarise", "segment_stats", "format_summary"]
