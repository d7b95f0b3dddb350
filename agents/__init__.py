"""Agents: DQN (with demonstrations), EQLM and the SB3 baselines, trained over many seeds.

MKL, torch's CPU BLAS, runs in its conditional numerical reproducibility mode in every
process that imports :mod:`lander` first (:mod:`lander.numerics`: ``MKL_CBWR=AVX2`` at the
portable level, ``AUTO`` at the native one). Without it MKL may choose a float64 product's
kernel by where each operand lies in memory: on some CPUs (an AMD EPYC here) an agent's
``P`` then rounds differently alone than at another position in a batch, and a seed's
numbers would depend on its batch-mates.
"""

import lander  # noqa: F401  (sets the arithmetic level before torch computes anything)
