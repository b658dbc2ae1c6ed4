"""Campaigns: thousands of randomized (or adversarially searched) approaches, each one an
approach script run through the same code path as ``svcctl simulate``, on a process pool or a
Dask cluster with identical results (issue 19).

Layers: :mod:`.spec` (the TOML spec) -> :mod:`.generator` (spec + index -> approach script) ->
:mod:`.cases` (one case -> one table row) -> :mod:`.engines` (local pool or Dask) ->
:mod:`.store` (Parquet parts, resume) -> :mod:`.aggregate` (report, plots, worst cases);
:mod:`.search` drives the generator's parameters toward the smallest safety margin.
"""
