"""Plots and reports that read stored results (MLflow, Optuna, files) only."""

import lander  # noqa: F401  (the arithmetic level, before numpy loads: lander.numerics)
