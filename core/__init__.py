"""svcctl's library: safety math, controller, perception, bags and reports.

Nothing in here imports typer or rich; the command line lives in :mod:`svcctl.cli`.
"""
