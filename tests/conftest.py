"""Test-suite settings: hypothesis runs the same examples everywhere and writes no database
into the repository (tests never write into the repository)."""

from hypothesis import settings

settings.register_profile("svcctl", derandomize=True, database=None, print_blob=True)
settings.load_profile("svcctl")
