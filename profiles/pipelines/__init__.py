"""Bundled pipelines; `paper-experiment` is the default of `svcctl simulate`."""
