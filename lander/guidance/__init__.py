"""Convex optimal-control guidance: minimum-fuel trajectories, demonstrations, terminal descent."""

from lander.guidance.problem import DescentProblem, GuidanceConfig, Trajectory
from lander.guidance.search import solve_min_fuel

__all__ = ["DescentProblem", "GuidanceConfig", "Trajectory", "solve_min_fuel"]
