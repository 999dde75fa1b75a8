"""Optuna gain tuning, sweeps and the ``smo-tune`` CLI."""
