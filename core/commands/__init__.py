"""One module per subcommand (``replay``, ``audit``, ``record``, ``compare``, ``detect``,
``learn-reference``, ``bench``, ``verify-limits``): plain functions the CLI and the Python API
call; no typer, no printing.
"""
