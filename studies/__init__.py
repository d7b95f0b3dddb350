"""Studies: the engine, its kinds (Optuna, PBT, the EQLM grid, validation), stores, readers.

Importing any of it imports :mod:`lander` first, which sets the arithmetic level of the
process (:mod:`lander.numerics`) before numpy loads: a Ray worker that imports a task's
module from here computes at its driver's level.
"""

import lander  # noqa: F401
