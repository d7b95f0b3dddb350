"""The Mars powered-descent environment (thesis chapter 4) and its guidance.

Importing the package registers ``lander/PoweredDescent-v0`` (discrete thrust) and
``lander/PoweredDescentContinuous-v0`` with Gymnasium (``gym.make_vec`` of either gives
:class:`~lander.vector.PoweredDescentVectorEnv`), after setting the arithmetic level of
this process and its children (:mod:`lander.numerics`: portable by default, before anything
here loads numpy).
"""

from lander import numerics

numerics.apply()

from gymnasium.envs.registration import register, registry

from lander.actions import ActionError, ActionSet
from lander.config import SCENARIOS, ConfigError, EnvConfig, make_config
from lander.env import PoweredDescentEnv
from lander.stats import terminal_table, terminal_table_markdown
from lander.vector import PoweredDescentVectorEnv, make_vector_env

ENV_ID = "lander/PoweredDescent-v0"
CONTINUOUS_ENV_ID = "lander/PoweredDescentContinuous-v0"

VECTOR_ENTRY_POINT = "lander.vector:PoweredDescentVectorEnv"
"""What ``gym.make_vec`` builds for both ids: B envs stepped as one numpy program."""

if ENV_ID not in registry:
    register(
        id=ENV_ID,
        entry_point="lander.env:PoweredDescentEnv",
        vector_entry_point=VECTOR_ENTRY_POINT,
        max_episode_steps=None,
    )
if CONTINUOUS_ENV_ID not in registry:
    register(
        id=CONTINUOUS_ENV_ID,
        entry_point="lander.env:PoweredDescentEnv",
        vector_entry_point=VECTOR_ENTRY_POINT,
        kwargs={"continuous": True},
    )

__all__ = [
    "CONTINUOUS_ENV_ID",
    "ENV_ID",
    "SCENARIOS",
    "ActionError",
    "ActionSet",
    "ConfigError",
    "EnvConfig",
    "PoweredDescentEnv",
    "PoweredDescentVectorEnv",
    "make_config",
    "make_vector_env",
    "terminal_table",
    "terminal_table_markdown",
]
