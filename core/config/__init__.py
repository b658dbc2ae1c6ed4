"""Configuration: every file a user writes, validated (DESIGN.md: robot limit sheets, sensor
profiles, approach scripts, cells, pipelines), and the bundled catalog of them.

The lowest layer above the errors: it knows nothing of the math that reads it.
"""
