"""Output: ``report.json`` and its schema, ``timeseries.csv``, figures and ``summary.md``, and
the MCAP export.
"""
