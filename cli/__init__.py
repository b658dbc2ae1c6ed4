"""The ``svcctl`` command line: thin typer wrappers around :mod:`svcctl.core`."""
