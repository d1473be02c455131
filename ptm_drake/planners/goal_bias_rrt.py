"""Goal-bias RRT: RRT that samples the goal itself with a fixed probability.

S. M. LaValle and J. J. Kuffner, "Randomized kinodynamic planning",
IJRR 20(5), 2001 (goal-biased sampling); defaults from the
zhm-real/PathPlanning ``rrt_2D`` baseline the paper compared against
(step 0.5, goal sample rate 0.05).
"""

from __future__ import annotations

from dataclasses import dataclass

from ptm_drake.planners.base import check_options
from ptm_drake.planners.rrt import RRT

__all__ = ["GoalBiasRRT", "GoalBiasRRTOptions"]


@dataclass(frozen=True)
class GoalBiasRRTOptions:
    step: float | None = None
    """Extension length. None: 0.2 x the space's maximum extent, the range every planner
    gets by default (OMPL's self-configured range; docs/benchmarking.md)."""
    goal_bias: float = 0.05
    """Probability of sampling the goal."""

    def __post_init__(self):
        check_options(self, step="length", goal_bias="fraction")


class GoalBiasRRT(RRT):
    name = "goal_bias_rrt"

    @classmethod
    def default_options(cls):
        return GoalBiasRRTOptions()
