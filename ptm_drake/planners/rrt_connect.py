"""RRT-Connect: bidirectional RRT with a greedy CONNECT heuristic.

J. J. Kuffner and S. M. LaValle, "RRT-Connect: an efficient approach to
single-query path planning", ICRA 2000.

Trees grow from start and goal in turn: one tree EXTENDs one ``step`` towards
a uniform sample, then the other tree CONNECTs, stepping repeatedly towards
the new node until it reaches it (solution) or is blocked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ptm_drake.planners.base import Planner, SearchOutcome, Tree, UniformBatchSampler, resolve_range, steer, check_options
from ptm_drake.problem import Problem, Progress, Status, TerminationCondition

__all__ = ["RRTConnect", "RRTConnectOptions"]


@dataclass(frozen=True)
class RRTConnectOptions:
    step: float | None = None
    """Extension length. None: 0.2 x the space's maximum extent, the range every planner
    gets by default (OMPL's self-configured range; docs/benchmarking.md)."""

    def __post_init__(self):
        check_options(self, step="length")


class RRTConnect(Planner):
    name = "rrt_connect"

    @classmethod
    def default_options(cls):
        return RRTConnectOptions()

    def _search(self, problem: Problem, termination: TerminationCondition, progress: Progress) -> SearchOutcome:
        step = resolve_range(self.options.step, problem.space)
        motion = problem.motion
        dim = problem.space.dim
        t_start, t_goal = Tree(dim), Tree(dim)
        t_start.add(problem.start, -1, 0.0)
        t_goal.add(problem.goal, -1, 0.0)
        sampler = UniformBatchSampler(self.rng, problem.space.lower, problem.space.upper)
        a, b = t_start, t_goal
        while not termination(progress):
            if progress.iterations:
                self._notify(progress, [t_start, t_goal])
            progress.iterations += 1
            x_rand = sampler.uniform()
            i_near = a.nearest(x_rand)
            x_new = steer(a.nodes[i_near], x_rand, step)
            if motion.check_motion(a.nodes[i_near], x_new):
                i_new = a.add(x_new, i_near, a.costs[i_near] + float(np.linalg.norm(x_new - a.nodes[i_near])))
                j = self._connect(b, x_new, step, motion, termination, progress)
                if j is not None:
                    pa, pb = a.path_to(i_new), b.path_to(j)
                    if a is t_start:
                        path = np.vstack([pa, pb[::-1][1:]])
                    else:
                        path = np.vstack([pb, pa[::-1][1:]])
                    progress.solved = True
                    return SearchOutcome(Status.EXACT_SOLUTION, path, [t_start, t_goal], progress.elapsed)
            a, b = b, a
        return SearchOutcome(Status.TIMEOUT, np.zeros((0, dim)), [t_start, t_goal], progress.elapsed)

    @staticmethod
    def _connect(tree: Tree, target, step, motion, termination, progress):
        """Step ``tree`` towards ``target``; the index of the node that reached it, or None."""
        i = tree.nearest(target)
        while not termination(progress):
            x = tree.nodes[i]
            x_next = steer(x, target, step)
            if not motion.check_motion(x, x_next):
                return None
            i = tree.add(x_next, i, tree.costs[i] + float(np.linalg.norm(x_next - x)))
            if np.array_equal(x_next, target):
                return i
        return None
