"""Agents: DQN (with demonstrations), EQLM and the SB3 baselines, trained over many seeds.

Importing the package turns on MKL's conditional numerical reproducibility (``MKL_CBWR=AUTO``)
unless the environment already sets it. Without it MKL, torch's CPU BLAS, may choose a
float64 product's kernel by where each operand lies in memory: on some CPUs (an AMD EPYC
here) an agent's ``P`` then rounds differently alone than at another position in a batch,
and a seed's numbers would depend on its batch-mates. AUTO keeps the CPU's own kernels and
removes that dependence. MKL reads the setting at its first call, so this import must come
before any torch arithmetic (``cli.main`` imports it first).
"""

import os

os.environ.setdefault("MKL_CBWR", "AUTO")
