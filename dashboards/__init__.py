"""Plots and reports that read stored results (MLflow, Optuna, files) only."""
