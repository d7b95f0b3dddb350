-- The MLflow backend lives in its own database next to Optuna's.
CREATE DATABASE mlflow;
