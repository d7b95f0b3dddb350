"""The study kinds the engine runs (the contract is :mod:`studies.kind`).

- :mod:`studies.kinds.optuna_trials`: ``tpe`` and ``grid`` studies of DQN/PPO/SB3 trials;
- :mod:`studies.kinds.eqlm_grid`: the chapter-6 EQLM grid (``eqlm-grid``);
- :mod:`studies.changed_env`: the changed-environment study, a reader of a stored grid.
"""
