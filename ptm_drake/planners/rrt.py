"""RRT: the rapidly-exploring random tree.

S. M. LaValle, "Rapidly-exploring random trees: a new tool for path
planning", TR 98-11, Iowa State University, 1998.

Each iteration samples x_rand uniformly (or the goal, with probability
``goal_bias``), steps ``step`` from the nearest node towards it and adds the
new node when the motion is valid. A new node within ``step`` of the goal
tries to connect to it; the search ends at the first connection.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ptm_drake.planners import compiled
from ptm_drake.planners.base import Planner, SearchOutcome, Tree, UniformBatchSampler, resolve_range, steer, check_options
from ptm_drake.problem import Problem, Progress, Status, TerminationCondition

__all__ = ["RRT", "RRTOptions"]


@dataclass(frozen=True)
class RRTOptions:
    step: float | None = None
    """Extension length. None: 0.2 x the space's maximum extent, the range every planner
    gets by default (OMPL's self-configured range; docs/benchmarking.md)."""
    goal_bias: float = 0.0
    """Probability of sampling the goal instead of a uniform state."""

    def __post_init__(self):
        check_options(self, step="length", goal_bias="fraction")


class RRT(Planner):
    name = "rrt"

    @classmethod
    def default_options(cls):
        return RRTOptions()

    def _begin(self, problem: Problem) -> None:
        """Per-solve set-up hook (subclasses prepare their samplers)."""
        self._sampler = UniformBatchSampler(self.rng, problem.space.lower, problem.space.upper)

    def _sample(self, problem: Problem) -> np.ndarray:
        if self.options.goal_bias > 0.0 and self._sampler.coin() < self.options.goal_bias:
            return problem.goal
        return self._sampler.uniform()

    def _finish(self, path: np.ndarray) -> None:
        """Hook called with the solution path (Extended RRT caches it)."""

    def _search(self, problem: Problem, termination: TerminationCondition, progress: Progress) -> SearchOutcome:
        step = resolve_range(self.options.step, problem.space)
        tree = Tree(problem.space.dim)
        tree.add(problem.start, -1, 0.0)
        self._begin(problem)
        plain = type(self)._sample is RRT._sample and type(self)._begin is RRT._begin
        fast = compiled.usable(self, problem, termination) if plain else None
        if fast is not None:
            return self._search_compiled(problem, termination, progress, tree, step, *fast)
        goal = problem.goal
        motion = problem.motion
        while not termination(progress):
            if progress.iterations:
                self._notify(progress, [tree])
            progress.iterations += 1
            x_rand = self._sample(problem)
            i_near = tree.nearest(x_rand)
            x_near = tree.nodes[i_near]
            x_new = steer(x_near, x_rand, step)
            if not motion.check_motion(x_near, x_new):
                continue
            d_new = float(np.linalg.norm(x_new - x_near))
            i_new = tree.add(x_new, i_near, tree.costs[i_near] + d_new)
            d_goal = float(np.linalg.norm(goal - x_new))
            if d_goal <= problem.goal_tolerance:
                path = tree.path_to(i_new)
            elif d_goal <= step and motion.check_motion(x_new, goal):
                i_goal = tree.add(goal, i_new, tree.costs[i_new] + d_goal)
                path = tree.path_to(i_goal)
            else:
                continue
            progress.solved = True
            self._finish(path)
            return SearchOutcome(Status.EXACT_SOLUTION, path, [tree], progress.elapsed)
        return SearchOutcome(Status.TIMEOUT, np.zeros((0, problem.space.dim)), [tree], progress.elapsed)

    def _search_compiled(self, problem, termination, progress, tree, step, loop, cap) -> SearchOutcome:
        """The loop of :meth:`_search` in compiled code (same samples, nodes, path and counts)."""
        kernels = compiled._kernels
        view, stream, sampler = kernels.TreeView(tree), kernels.SampleStream(), self._sampler
        chunks = compiled.Chunks(cap)
        while not termination(progress):
            n = chunks.next(progress.iterations)
            compiled.feed(stream, sampler, coins=True)
            code, done, i_end = kernels.rrt_iterations(loop, view, stream, problem.goal, self.options.goal_bias,
                                                       problem.goal_tolerance, step, n)
            chunks.done(done)
            if compiled.settle(code, done, stream, sampler, loop, problem, progress, coins=True):
                progress.solved = True
                path = tree.path_to(i_end)
                self._finish(path)
                return SearchOutcome(Status.EXACT_SOLUTION, path, [tree], progress.elapsed)
        return SearchOutcome(Status.TIMEOUT, np.zeros((0, problem.space.dim)), [tree], progress.elapsed)
