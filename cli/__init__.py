"""The ``lander`` command: one module per subcommand, the only layer above dashboards/.

Importing any of it imports :mod:`lander` first, which sets the arithmetic level of the
process (:mod:`lander.numerics`) before numpy loads.
"""

import lander  # noqa: F401
