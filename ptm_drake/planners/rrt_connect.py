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

from ptm_drake.planners import compiled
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
        fast = compiled.usable(self, problem, termination)
        if fast is not None:
            return self._search_compiled(problem, termination, progress, t_start, t_goal, sampler, step, *fast)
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

    def _search_compiled(self, problem, termination, progress, t_start, t_goal, sampler, step, loop,
                         cap) -> SearchOutcome:
        """The loop of :meth:`_search` in compiled code (same samples, nodes, path and counts)."""
        kernels = compiled._kernels
        views = {id(t): kernels.TreeView(t) for t in (t_start, t_goal)}
        stream = kernels.SampleStream()
        chunks = compiled.Chunks(cap)
        a, b = t_start, t_goal
        while not termination(progress):
            n = chunks.next(progress.iterations)
            compiled.feed(stream, sampler)
            # At an iteration limit the Python loop's last CONNECT hears the limit before it steps.
            last_connects = not chunks.last_is_final(progress.iterations, n)
            code, done, swapped, i, j = kernels.rrt_connect_iterations(
                loop, views[id(a)], views[id(b)], stream, step, n, last_connects)
            chunks.done(done)
            solved = compiled.settle(code, done, stream, sampler, loop, problem, progress)
            if swapped:
                a, b = b, a
            if solved:
                progress.solved = True
                return SearchOutcome(Status.EXACT_SOLUTION, self._join(a, i, b, j, t_start),
                                     [t_start, t_goal], progress.elapsed)
        return SearchOutcome(Status.TIMEOUT, np.zeros((0, problem.space.dim)), [t_start, t_goal], progress.elapsed)

    @staticmethod
    def _join(a: Tree, i: int, b: Tree, j: int, t_start: Tree) -> np.ndarray:
        """The path start -> goal through node i of tree a and node j of tree b."""
        pa, pb = a.path_to(i), b.path_to(j)
        return np.vstack([pa, pb[::-1][1:]]) if a is t_start else np.vstack([pb, pa[::-1][1:]])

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
