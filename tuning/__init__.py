"""Optuna gain tuning: search spaces, the batched objective, storages, studies, sweeps,
Pareto fronts and exported presets, and the ``tune`` / ``sweep`` subcommands.

Modules, one concept each: :mod:`~tuning.space` (what is searched),
:mod:`~tuning.objective` (a population of settings -> objectives and constraints),
:mod:`~tuning.storage` (where a study lives), :mod:`~tuning.samplers`,
:mod:`~tuning.study` (a study's identity, resume, dead workers), :mod:`~tuning.search`
(the paper presets and the batched ask/tell loop), :mod:`~tuning.sweep` (grids and
random sets without Optuna), :mod:`~tuning.pareto` (fronts, hypervolume, presets),
:mod:`~tuning.plots`, :mod:`~tuning.tune` (the ``tune`` command's files) and
:mod:`~tuning.cli`. The ``smo-tune`` entry point that assembles every package's
subcommands is ``studies.cli``: this package never imports ``studies``.
"""
