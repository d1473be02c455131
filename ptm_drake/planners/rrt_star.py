"""RRT*: asymptotically optimal RRT with choose-parent and rewiring.

S. Karaman and E. Frazzoli, "Sampling-based algorithms for optimal motion
planning", IJRR 30(7), 2011.

The neighbourhood radius is min(gamma * sqrt(ln n / n), max_radius), as in
the zhm-real/PathPlanning baseline (gamma 20). After the first solution the
planner keeps improving for ``refine_iterations`` more iterations (or until
the termination condition says stop, e.g. :class:`ExactSolution`) and returns
the best path found.
"""

from __future__ import annotations

import math

from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from ptm_drake.planners import compiled
from ptm_drake.planners.base import Planner, SearchOutcome, Tree, UniformBatchSampler, resolve_range, steer, check_options
from ptm_drake.problem import Problem, Progress, Status, TerminationCondition

__all__ = ["RRTStar", "RRTStarOptions", "rewiring_radius_rule", "rewiring_radius_constants"]

REWIRE_EPS = 1e-12
"""A neighbour is rewired when the new node shortens its cost by more than this many of the
scene's length units (``ptm_drake.space.length_unit``: 1e-12 on the paper map, 1e-9 in mm)."""


def rewiring_radius_constants(gamma: float | None, max_radius: float | None, step: float, space):
    """(gamma, cap) of :func:`rewiring_radius_rule`, OMPL's defaults for None."""
    d = space.dim
    if gamma is None:
        measure = float(np.prod(space.upper - space.lower))
        unit_ball = math.pi ** (d / 2) / math.gamma(d / 2 + 1)
        gamma = 1.1 * 2.0 * (1.0 + 1.0 / d) ** (1.0 / d) * (measure / unit_ball) ** (1.0 / d)
    return gamma, (step if max_radius is None else float(max_radius))


def rewiring_radius_rule(gamma: float | None, max_radius: float | None, step: float, space):
    """n -> min(gamma (ln n / n)^(1/d), max_radius), with OMPL's defaults for None
    (``RRTstar::calculateRewiringLowerBounds``: rewire factor 1.1, the space's measure)."""
    gamma, cap = rewiring_radius_constants(gamma, max_radius, step, space)
    inv_d = 1.0 / space.dim

    def radius(n: int) -> float:
        return min(gamma * (math.log(n) / n) ** inv_d, cap) if n > 1 else cap

    return radius


@dataclass(frozen=True)
class RRTStarOptions:
    step: float | None = None
    """Extension length. None: 0.2 x the space's maximum extent, the range every planner
    gets by default (OMPL's self-configured range; docs/benchmarking.md)."""
    goal_bias: float = 0.1
    """Probability of sampling the goal."""
    gamma: float | None = None
    """Rewiring radius constant: r = min(gamma (ln n / n)^(1/d), max_radius). None: OMPL's
    choice, 1.1 x 2 (1 + 1/d)^(1/d) (measure of the space / volume of the unit d-ball)^(1/d)."""
    max_radius: float | None = None
    """Upper bound of the rewiring radius. None: the step (OMPL caps it at its range)."""
    refine_iterations: int | None = 1000
    """Iterations spent improving the path after the first solution. None: refine until the
    termination condition stops the run (an anytime planner, as OMPL's RRT*)."""

    def __post_init__(self):
        check_options(self, step="length", goal_bias="fraction", gamma="length", max_radius="length", refine_iterations="count0")


class RRTStar(Planner):
    name = "rrt_star"

    @classmethod
    def default_options(cls):
        return RRTStarOptions()

    def _search(self, problem: Problem, termination: TerminationCondition, progress: Progress) -> SearchOutcome:
        o = self.options
        tree = Tree(problem.space.dim)
        tree.add(problem.start, -1, 0.0)
        children: dict[int, list[int]] = defaultdict(list)
        sampler = UniformBatchSampler(self.rng, problem.space.lower, problem.space.upper)
        goal = problem.goal
        motion = problem.motion
        goal_nodes: list[int] = []
        solved_at = None
        first_solution_s = 0.0
        step = resolve_range(o.step, problem.space)
        self._radius_rule = rewiring_radius_rule(o.gamma, o.max_radius, step, problem.space)
        self._rewire_eps = REWIRE_EPS * problem.space.length_unit
        fast = compiled.usable(self, problem, termination)
        if fast is not None:
            return self._search_compiled(problem, termination, progress, tree, sampler, step, *fast)
        while not termination(progress):
            if solved_at is not None and o.refine_iterations is not None \
                    and progress.iterations - solved_at >= o.refine_iterations:
                break
            if progress.iterations:
                self._notify(progress, [tree])
            progress.iterations += 1
            x_rand = goal if (o.goal_bias > 0 and sampler.coin() < o.goal_bias) else sampler.uniform()
            i_near = tree.nearest(x_rand)
            x_near = tree.nodes[i_near]
            x_new = steer(x_near, x_rand, step)
            if not motion.check_motion(x_near, x_new):
                continue
            cost, i_new = self._insert(tree, children, motion, i_near, x_new)
            d_goal = float(np.linalg.norm(goal - x_new))
            if d_goal <= step and motion.check_motion(x_new, goal):
                goal_nodes.append(i_new)
                if solved_at is None:
                    solved_at = progress.iterations
                    first_solution_s = progress.elapsed
                    progress.solved = True
            if goal_nodes:  # rewiring may have shortened the best solution
                progress.best_length = self._best_goal_cost(tree, goal_nodes, goal)
        return self._outcome(problem, tree, goal_nodes, first_solution_s, progress)

    def _outcome(self, problem, tree, goal_nodes, first_solution_s, progress) -> SearchOutcome:
        if not goal_nodes:
            return SearchOutcome(Status.TIMEOUT, np.zeros((0, problem.space.dim)), [tree], progress.elapsed)
        path = self._goal_path(tree, goal_nodes, problem.goal)
        return SearchOutcome(Status.EXACT_SOLUTION, path, [tree], progress.elapsed,
                             extra={"first_solution_s": first_solution_s})

    def _search_compiled(self, problem, termination, progress, tree, sampler, step, loop, cap) -> SearchOutcome:
        """The loop of :meth:`_search` in compiled code (same samples, nodes, path and counts)."""
        o, kernels = self.options, compiled._kernels
        gamma, radius_cap = rewiring_radius_constants(o.gamma, o.max_radius, step, problem.space)
        view, stream, children = kernels.TreeView(tree), kernels.SampleStream(), kernels.ChildLists()
        goal_nodes: list[int] = []
        solved_at, first_solution_s = None, 0.0
        chunks = compiled.Chunks(cap)
        while not termination(progress):
            n = chunks.next(progress.iterations)
            if solved_at is not None and o.refine_iterations is not None:
                n = min(n, solved_at + o.refine_iterations - progress.iterations)
                if n <= 0:
                    break
            compiled.feed(stream, sampler, coins=True)
            code, done, i_goal = kernels.rrt_star_iterations(loop, view, children, stream, problem.goal, o.goal_bias,
                                                             step, gamma, radius_cap, 1.0 / problem.space.dim,
                                                             self._rewire_eps, n)
            chunks.done(done)
            if compiled.settle(code, done, stream, sampler, loop, problem, progress, coins=True):
                goal_nodes.append(i_goal)
                if solved_at is None:
                    solved_at, first_solution_s = progress.iterations, progress.elapsed
                    progress.solved = True
            if goal_nodes:
                progress.best_length = self._best_goal_cost(tree, goal_nodes, problem.goal)
        return self._outcome(problem, tree, goal_nodes, first_solution_s, progress)

    def _insert(self, tree: Tree, children, motion, i_near: int, x_new: np.ndarray) -> tuple[float, int]:
        """Choose-parent and rewiring for a new node x_new reached from i_near: (cost, index)."""
        o = self.options
        x_near = tree.nodes[i_near]
        radius = self._radius_rule(tree.size + 1)
        near = tree.near(x_new, radius)
        near = near[near != i_near]
        # Choose the parent that gives the cheapest valid connection.
        parent = i_near
        cost = tree.costs[i_near] + float(np.linalg.norm(x_new - x_near))
        ok = np.zeros(0, dtype=bool)
        if near.size:
            dist = np.linalg.norm(tree.nodes[near] - x_new, axis=1)
            via = tree.costs[near] + dist
            ok = motion.check_motions(tree.nodes[near], np.repeat(x_new[None], near.size, 0))
            cand = np.where(ok, via, np.inf)
            j = int(np.argmin(cand))
            if cand[j] < cost:
                parent, cost = int(near[j]), float(cand[j])
        i_new = tree.add(x_new, parent, cost)
        children[parent].append(i_new)
        # Rewire neighbours through the new node when that is cheaper.
        if near.size:
            new_cost = cost + dist
            better = ok & (new_cost < tree.costs[near] - self._rewire_eps)
            for j in np.nonzero(better)[0]:
                k = int(near[j])
                children[int(tree.parents[k])].remove(k)
                tree.parents[k] = i_new
                children[i_new].append(k)
                self._propagate(tree, children, k, float(new_cost[j]))
        return cost, i_new

    @staticmethod
    def _best_goal_cost(tree: Tree, goal_nodes: list[int], goal: np.ndarray) -> float:
        g = np.asarray(goal_nodes)
        return float((tree.costs[g] + np.linalg.norm(tree.nodes[g] - goal, axis=1)).min())

    @staticmethod
    def _goal_path(tree: Tree, goal_nodes: list[int], goal: np.ndarray) -> np.ndarray:
        """Path through the goal-connected node of least total cost (rewiring changes costs,
        so it is chosen at the end)."""
        g = np.asarray(goal_nodes)
        total = tree.costs[g] + np.linalg.norm(tree.nodes[g] - goal, axis=1)
        path = tree.path_to(int(g[int(np.argmin(total))]))
        if np.linalg.norm(path[-1] - goal) > 0.0:
            path = np.vstack([path, goal[None]])
        return path

    @staticmethod
    def _propagate(tree: Tree, children, k: int, cost: float) -> None:
        delta = cost - tree.costs[k]
        stack = [k]
        while stack:
            m = stack.pop()
            tree.costs[m] += delta
            stack.extend(children[m])
