"""Bundled campaign specs (`svcctl campaign NAME`); `paper-randomized` is the paper's experiment
with randomized people."""
