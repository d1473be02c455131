"""Extended RRT (ERRT): RRT with a waypoint cache for replanning.

J. Bruce and M. Veloso, "Real-time randomized path planning for robot
navigation", IROS 2002.

The sampler picks the goal with probability ``p_goal``, a random waypoint of
an earlier plan with probability ``p_waypoint`` (once the cache holds any),
and a uniform state otherwise. Every solution's waypoints enter the cache,
which this planner object keeps across ``solve`` calls (replans), bounded at
``cache_size`` entries with the oldest dropped first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ptm_drake.planners.base import check_options
from ptm_drake.planners.rrt import RRT

__all__ = ["ExtendedRRT", "ExtendedRRTOptions"]


@dataclass(frozen=True)
class ExtendedRRTOptions:
    step: float | None = None
    """Extension length. None: 0.2 x the space's maximum extent, the range every planner
    gets by default (OMPL's self-configured range; docs/benchmarking.md)."""
    p_goal: float = 0.1
    """Probability of sampling the goal (zhm-real/PathPlanning: 0.1)."""
    p_waypoint: float = 0.6
    """Probability of sampling a cached waypoint (zhm-real/PathPlanning: 0.6)."""
    cache_size: int = 100
    """Most waypoints kept across replans."""

    def __post_init__(self):
        check_options(self, step="length", p_goal="fraction", p_waypoint="fraction", cache_size="count0")


class ExtendedRRT(RRT):
    name = "extended_rrt"

    def __init__(self, *, rng: np.random.Generator, options=None):
        super().__init__(rng=rng, options=options)
        self.waypoint_cache = np.zeros((0, 0))

    @classmethod
    def default_options(cls):
        return ExtendedRRTOptions()

    def _sample(self, problem):
        c = self._sampler.coin()
        if c < self.options.p_goal:
            return problem.goal
        cache = self.waypoint_cache
        if len(cache) and cache.shape[1] == problem.space.dim and c < self.options.p_goal + self.options.p_waypoint:
            return cache[int(self._sampler.coin() * len(cache)) % len(cache)].copy()
        return self._sampler.uniform()

    def _finish(self, path):
        if self.waypoint_cache.shape[1:] != path.shape[1:]:
            self.waypoint_cache = np.zeros((0, path.shape[1]))
        self.waypoint_cache = np.concatenate([self.waypoint_cache, path])[-self.options.cache_size:]

    def clear_cache(self) -> None:
        self.waypoint_cache = np.zeros((0, 0))
