"""The ``lander`` command: one module per subcommand, the only layer above dashboards/.

Importing any of it imports :mod:`lander` first, which sets the arithmetic level of the
process (:mod:`lander.numerics`) before numpy loads. A ``LANDER_NUMERICS`` of no known
level is the command's one-line refusal (``cli.main``), not also a library's warning.
"""

import warnings

warnings.filterwarnings("ignore", message="LANDER_NUMERICS=")

import lander  # noqa: E402, F401
