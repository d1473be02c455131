"""systems/collision.py: the ddr_arm model, the Drake checker wrappers and planning on them."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from pydrake.multibody.tree import JointIndex

from ptm_drake.geometry import Box, Sphere
from ptm_drake.planners import make_planner
from ptm_drake.problem import TimeLimit
from ptm_drake.scenario import load_scenario
from ptm_drake.space import ObstacleValidityChecker, RealVectorSpace
from ptm_drake.systems.collision import (
    ARM_JOINTS,
    BASE_JOINT,
    FOLDED_ARM,
    FOOTPRINT_RADIUS,
    TOOL_FRAME,
    WHEEL_JOINTS,
    build_robot_diagram,
    make_drake_problem,
)
from ptm_drake.systems.robot import arm_position_indices, base_position_indices, wheel_position_indices

# Footprint of the base seen from above (urdf/ddr_arm.urdf): x in [-0.40, 0.20],
# y in [-0.25, 0.25] about base_link, with the folded arm inside it. It contains
# the disc of radius R_IN = 0.20 about the base origin and lies inside the disc
# of radius R_OUT = |(-0.40, 0.20)|, whatever the heading.
R_IN = 0.20
R_OUT = FOOTPRINT_RADIUS
assert R_OUT == pytest.approx(math.hypot(0.40, 0.20))
PADDING = 0.05  # make_drake_problem's default robot-environment padding
OBSTACLES = ("wall_left", "wall_top", "wall_bottom", "wall_right", "box_1", "box_2", "box_3", "box_4",
             "circle_1", "circle_2", "circle_3", "circle_4", "circle_5")
# The arm problem: the base parked 0.3 m in front of box_1 (y = 12), facing it;
# the arm swings from pointing left to pointing right, and the straight swing
# sweeps it through the box, so the planner must lift it over.
ARM_BASE = (18.0, 11.5, math.pi / 2)
ARM_START = np.array([1.57, 1.3, 0.3, 0.0, 0.0, 0.0])
ARM_GOAL = np.array([-1.57, 1.3, 0.3, 0.0, 0.0, 0.0])

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def paper_2d():
    return load_scenario("paper-2d")


@pytest.fixture
def base_problem():
    return make_drake_problem(joints="base", start=[3.0, 8.0, 0.0], goal=[11.0, 16.0, 1.0])


@pytest.fixture
def arm_problem():
    return make_drake_problem(joints="arm", start=ARM_START, goal=ARM_GOAL, base_pose=ARM_BASE)


def _dense_path_free(problem, path, spacing=0.01) -> bool:
    """Every edge again through CheckEdgeCollisionFree, and densely (5x finer than its step)."""
    checker, subspace = problem.validity.checker, problem.validity.subspace
    if not problem.space.contains(path).all():
        return False
    for a, b in zip(path[:-1], path[1:]):
        qa, qb = subspace.full(a)[0], subspace.full(b)[0]
        if not checker.CheckEdgeCollisionFree(qa, qb):
            return False
        n = max(2, int(np.ceil(checker.ComputeConfigurationDistance(qa, qb) / spacing)) + 1)
        qs = [qa + t * (qb - qa) for t in np.linspace(0.0, 1.0, n)]
        if not all(checker.CheckConfigsCollisionFree(qs, parallelize=False)):
            return False
    return True


def test_urdf_parses_with_planar_base_wheels_and_six_arm_joints():
    diagram, robot, scene = build_robot_diagram(scene_url=None)
    dut = diagram.plant()
    assert scene is None
    assert dut.num_positions() == 3 + 2 + 6 == dut.num_velocities()
    base = dut.GetJointByName(BASE_JOINT, robot)
    assert base.type_name() == "planar" and base.num_positions() == 3 and base.position_start() == 0
    for k, name in enumerate(WHEEL_JOINTS):
        wheel = dut.GetJointByName(name, robot)
        assert wheel.type_name() == "revolute" and wheel.position_start() == 3 + k
    expected = {
        "shoulder_pan": (-math.pi, math.pi), "shoulder_lift": (-2.0, 2.0), "elbow": (-2.8, 2.8),
        "wrist_1": (-math.pi, math.pi), "wrist_2": (-math.pi, math.pi), "wrist_3": (-math.pi, math.pi),
    }
    assert tuple(expected) == ARM_JOINTS
    for k, name in enumerate(ARM_JOINTS):
        joint = dut.GetJointByName(name, robot)
        assert joint.type_name() == "revolute" and joint.position_start() == 5 + k
        lo, hi = expected[name]
        assert joint.position_lower_limits()[0] == pytest.approx(lo, abs=1e-4)
        assert joint.position_upper_limits()[0] == pytest.approx(hi, abs=1e-4)
        assert joint.velocity_upper_limits()[0] > 0
        actuator = dut.GetJointActuatorByName(f"{name}_motor", robot)
        assert actuator.joint().name() == name and actuator.effort_limit() > 0
    # The only other joints are welds (casters, tool frame): nothing else moves.
    others = [dut.get_joint(JointIndex(i)) for i in range(dut.num_joints())]
    assert sum(j.num_positions() for j in others) == 11
    dut.GetFrameByName(TOOL_FRAME, robot)
    context = dut.CreateDefaultContext()
    assert 25.0 < dut.CalcTotalMass(context) < 35.0
    for body_name in ("base_link", "left_wheel", "right_wheel", "caster_rear", "caster_front") + (
            "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link"):
        body = dut.GetBodyByName(body_name, robot)
        assert body.default_mass() > 0 and dut.GetCollisionGeometriesForBody(body)
        assert body.default_spatial_inertia().IsPhysicallyValid()


def test_models_use_package_uris_only():
    for path in (ROOT / "urdf").glob("*.urdf"):
        text = path.read_text()
        for key in ("filename=", "<uri>"):
            for part in text.split(key)[1:]:
                assert part.lstrip("\"'").startswith("package://"), f"{path.name}: non-package URI"


def test_obstacle_inside_is_invalid_free_space_is_valid(base_problem):
    dut = base_problem.validity
    assert dut.obstacle_names == OBSTACLES
    inside = [[7.0, 12.0, 0.0], [18.0, 13.0, 0.5], [37.0, 23.0, -1.0], [0.5, 15.0, 0.0], [27.0, 10.0, 2.0]]
    free = [[10.0, 20.0, 0.3], [2.0, 2.0, 0.0], [30.0, 4.0, -2.5], [45.0, 10.0, 1.0]]
    assert not dut.is_valid(inside).any()
    assert dut.is_valid(free).all()
    assert (dut.clearance(inside) <= 0).all() and (dut.clearance(free) > 0).all()
    # Outside the planning space's bounds is invalid, whatever Drake says.
    assert not dut.is_valid([[10.0, 20.0, 4.0]])[0]


def test_edge_through_a_wall_is_invalid(base_problem):
    dut = base_problem.motion
    a, b = np.array([24.0, 10.0, 0.0]), np.array([30.0, 10.0, 0.0])  # across box_3, x in [26, 28]
    assert base_problem.validity.is_valid([a, b]).all()
    assert not dut.check_motion(a, b)
    assert dut.check_motion([24.0, 5.0, 0.0], [30.0, 5.0, 0.5])  # below the box: free
    # Batches agree with single checks.
    assert dut.check_motions([a, [24.0, 5.0, 0.0]], [b, [30.0, 5.0, 0.5]]).tolist() == [False, True]
    assert dut.motion_checks == 4


def test_agrees_with_pure_python_paper_2d_checker(paper_2d, base_problem):
    # The python checker sees a point robot with obstacles inflated by its safe
    # distance; the Drake checker sees the real footprint plus PADDING. A
    # footprint that contains the disc R_IN and lies in the disc R_OUT (any
    # heading) is surely in collision when the base point is closer than
    # R_IN + PADDING to an obstacle and surely free when it is farther than
    # R_OUT + PADDING. Between the two, the answer depends on the heading, so
    # the test keeps points whose point clearance is outside that band by more
    # than TOL (1 cm, for rounding; obstacles are 1 m tall and the robot's
    # geometry is below 0.6 m, so the contact question is planar).
    tol = 0.01
    space2d = RealVectorSpace(paper_2d.lower, paper_2d.upper)
    env = dataclasses.replace(paper_2d, safe_distance=0.0).environment()
    point = ObstacleValidityChecker(space2d, env.obstacles_at(0.0))
    surely_free = ObstacleValidityChecker(
        space2d, dataclasses.replace(paper_2d, safe_distance=R_OUT + PADDING).environment().obstacles_at(0.0))
    rng = np.random.default_rng(20240917)
    pts = space2d.sample_uniform(rng, 2000)
    c = point.clearance(pts)
    away = (c < R_IN + PADDING - tol) | (c > R_OUT + PADDING + tol)
    pts = pts[away][:200]
    assert len(pts) == 200
    states = np.column_stack([pts, rng.uniform(-math.pi, math.pi, len(pts))])
    expected = surely_free.is_valid(pts)
    assert 20 <= expected.sum() <= 190  # both answers are exercised
    got = base_problem.validity.is_valid(states)
    assert np.array_equal(got, expected), f"disagree at {states[got != expected]}"

    # Per obstacle, out of contact, the footprint's distance lies between the
    # point's distance minus R_OUT and minus R_IN (less the padding;
    # clearances are scaled by the Lipschitz constant into configuration-space
    # units, and obstacles beyond the influence distance are not measured).
    dut = base_problem.validity
    # (Clearances are also less the motion validator's margin: added back here.)
    drake = dut.obstacle_clearances(states[:50]) * dut.lipschitz + dut.motion_margin
    d_point = np.column_stack([_distance(pts[:50], ob) for ob in paper_2d.obstacles])
    seen = (drake < dut.influence_distance - 1e-9) & (d_point > R_OUT + tol)
    lo, hi = d_point - R_OUT - PADDING - tol, d_point - R_IN - PADDING + tol
    assert seen.any()
    assert np.all((drake >= lo) | ~seen) and np.all((drake <= hi) | ~seen)


def _distance(points, ob):
    if isinstance(ob, Sphere):
        return np.linalg.norm(points - np.asarray(ob.center), axis=1) - ob.radius
    assert isinstance(ob, Box)
    gap = np.maximum(np.maximum(np.asarray(ob.lower) - points, points - np.asarray(ob.upper)), 0.0)
    return np.linalg.norm(gap, axis=1)


@pytest.mark.parametrize("which", ["base", "arm"])
def test_clearance_certifies_a_free_ball(which, base_problem, arm_problem):
    # IRPA skips the motion check of a segment shorter than its endpoints'
    # clearances, so any straight move shorter than clearance(x) must be free,
    # and accepted by the motion validator (the path IRPA returns must pass it).
    problem = base_problem if which == "base" else arm_problem
    dut = problem.validity
    rng = np.random.default_rng(5)
    x = problem.space.sample_uniform(rng, 800)
    x = x[dut.is_valid(x)]
    r = dut.clearance(x)
    # A valid state within the motion margin of contact certifies nothing.
    x, r = x[r > 0][:40], r[r > 0][:40]
    assert len(x) >= 20
    u = rng.normal(size=x.shape)
    y = x + 0.999 * r[:, None] * u / np.linalg.norm(u, axis=1, keepdims=True)
    y = np.clip(y, problem.space.lower, problem.space.upper)  # a shorter move in the same ball
    for a, b in zip(x, y):
        assert _dense_path_free(problem, np.stack([a, b]), spacing=0.005)
        assert problem.motion.check_motion(a, b)


def test_segments_certified_by_clearance_balls_are_free_everywhere(base_problem):
    # Long base segments are certified by clearance balls (CalcRobotClearance) and samples
    # where the balls leave gaps: every accepted one must be free at dense points, and the
    # verdicts on these segments agree with sampling alone (the balls save samples).
    dut = base_problem.motion
    rng = np.random.default_rng(11)
    x = base_problem.space.sample_uniform(rng, 600)
    x = x[base_problem.validity.is_valid(x)]
    a, b = x[0::2][:150], x[1::2][:150]
    b = a + np.clip(b - a, -8.0, 8.0)  # up to 8 m: many cross an obstacle, many do not
    b = np.clip(b, base_problem.space.lower, base_problem.space.upper)
    accepted = dut.check_motions(a, b)
    assert dut.clearances_checked > 0
    assert 10 <= accepted.sum() <= len(a) - 10
    for p, q in zip(a[accepted], b[accepted]):
        assert _dense_path_free(base_problem, np.stack([p, q]), spacing=0.01)
    sampled = make_drake_problem(joints="base", start=[3.0, 8.0, 0.0], goal=[11.0, 16.0, 1.0]).motion
    sampled._balls = 0.0  # samples only
    assert sampled.check_motions(a, b).tolist() == accepted.tolist()
    assert sampled.samples_checked > dut.samples_checked


@pytest.mark.parametrize("which", ["base", "arm"])
def test_clearance_and_inhibition_agree_with_the_obstacle_clearances(which, base_problem, arm_problem):
    problem = base_problem if which == "base" else arm_problem
    dut = problem.validity
    x = problem.space.sample_uniform(np.random.default_rng(3), 300)
    x = x[dut.is_valid(x)][:60]
    c = dut.obstacle_clearances(x)
    for band in (0.2, 1.0, 5.0):
        clearance, inhibition = dut.clearance_and_inhibition(x, band)
        assert np.array_equal(clearance, c.min(axis=1))
        assert np.allclose(inhibition, np.maximum(band - c, 0.0).sum(axis=1), rtol=0, atol=1e-12)


def test_arm_problem_needs_a_detour(arm_problem):
    assert arm_problem.validity.is_valid([ARM_START, ARM_GOAL]).all()
    assert not arm_problem.motion.check_motion(ARM_START, ARM_GOAL)
    assert arm_problem.validity.obstacle_names[-1] == "self"


@pytest.mark.parametrize("which", ["base", "arm", "all"])
def test_subspaces_hold_the_wheels_at_zero(which):
    base_pose, arm = (5.0, 6.0, 0.5), np.array([0.3, 1.0, 0.5, 0.0, 0.2, 0.0])
    dim = {"base": 3, "arm": 6, "all": 9}[which]
    start = {"base": base_pose, "arm": arm, "all": np.concatenate([base_pose, arm])}[which]
    problem = make_drake_problem(joints=which, start=start, goal=start, base_pose=(2.0, 2.0, 0.0))
    dut = problem.validity.subspace
    assert dut.dim == problem.space.dim == dim
    plant = problem.validity.checker.plant()
    (robot,) = problem.validity.checker.robot_model_instances()
    q = dut.full([start])[0]
    assert q.shape == (plant.num_positions(),) == (11,)
    assert np.array_equal(q[wheel_position_indices(plant, robot)], [0.0, 0.0])
    assert not set(dut.indices.tolist()) & set(wheel_position_indices(plant, robot).tolist())
    expected_base = (2.0, 2.0, 0.0) if which == "arm" else base_pose
    expected_arm = FOLDED_ARM if which == "base" else arm
    assert np.array_equal(q[base_position_indices(plant, robot)], expected_base)
    assert np.array_equal(q[arm_position_indices(plant, robot)], expected_arm)


def test_motion_bound_is_a_lipschitz_bound_for_all_joints():
    # Random straight moves in the 9-D "all" space: no collision-geometry
    # vertex (box corners, points on cylinder rims, sphere centres +- r) moves
    # farther than L |dq|. Wheels and casters are part of the robot.
    problem = make_drake_problem(joints="all", start=np.zeros(9), goal=np.zeros(9), base_pose=(5.0, 5.0, 0.0))
    lipschitz = problem.validity.lipschitz
    checker, subspace = problem.validity.checker, problem.validity.subspace
    plant = checker.plant()
    inspector = checker.model().scene_graph().model_inspector()
    (robot,) = checker.robot_model_instances()
    points = []  # (body, point in body frame)
    for b in plant.GetBodyIndices(robot):
        body = plant.get_body(b)
        for g in plant.GetCollisionGeometriesForBody(body):
            X_BG = inspector.GetPoseInFrame(g)
            for p in _sample_surface(inspector.GetShape(g)):
                points.append((body, X_BG.multiply(p)))
    rng = np.random.default_rng(3)
    lo, hi = np.array([4.0, 4.0, -math.pi]), np.array([6.0, 6.0, math.pi])
    arm_lo = problem.space.lower[3:]
    arm_hi = problem.space.upper[3:]
    worst = 0.0
    for _ in range(30):
        a = np.concatenate([rng.uniform(lo, hi), rng.uniform(arm_lo, arm_hi)])
        b = a + rng.normal(scale=0.05, size=9)
        pa = _world_points(plant, subspace.full(a)[0], points)
        pb = _world_points(plant, subspace.full(b)[0], points)
        worst = max(worst, float(np.max(np.linalg.norm(pb - pa, axis=1)) / np.linalg.norm(b - a)))
    assert 0.25 * lipschitz < worst <= lipschitz  # the bound holds and is not vacuous


def _sample_surface(shape):
    from pydrake.geometry import Box as DBox, Cylinder as DCylinder, Sphere as DSphere

    if isinstance(shape, DSphere):
        r = shape.radius()
        return [np.array(v) * r for v in np.vstack([np.eye(3), -np.eye(3)])]
    if isinstance(shape, DBox):
        h = 0.5 * np.asarray(shape.size())
        return [h * np.array([sx, sy, sz]) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    assert isinstance(shape, DCylinder)
    r, h = shape.radius(), 0.5 * shape.length()
    return [np.array([r * math.cos(t), r * math.sin(t), z]) for t in np.linspace(0, 2 * math.pi, 12, endpoint=False)
            for z in (-h, h)]


def _world_points(plant, q, points):
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    return np.array([plant.EvalBodyPoseInWorld(context, body).multiply(p) for body, p in points])


@pytest.mark.parametrize("planner", ["irpa", "rrt_connect"])
@pytest.mark.parametrize("which", ["base", "arm"])
def test_planners_solve_drake_problems(planner, which, base_problem, arm_problem):
    problem = base_problem if which == "base" else arm_problem
    # IRPA deploys its sensors over the base's (x, y); the arm's joint space has none.
    dut = make_planner(planner, rng=np.random.default_rng(0))
    result = dut.solve(problem, TimeLimit(15.0))
    assert result.success, result.status
    path = result.path
    assert np.allclose(path[0], problem.start)
    assert np.linalg.norm(path[-1] - problem.goal) <= problem.goal_tolerance
    assert result.collision_checks > 0
    assert _dense_path_free(problem, path)


def test_remembered_distances_are_lower_bounds(base_problem):
    # The motion validator's clearance balls take the distance at x from a remembered ball,
    # d(p) - D(x - p): it must never exceed the distance measured at x.
    dut = base_problem.motion
    rng = np.random.default_rng(21)
    x = base_problem.space.sample_uniform(rng, 400)
    x = x[base_problem.validity.is_valid(x)][:40]
    for p in x:
        dut.remember_distance(p, dut._least_distance(dut.subspace.full(p)[0]))
    near = x + rng.normal(scale=0.3, size=x.shape) * [1.0, 1.0, 0.3]
    near = np.clip(near, base_problem.space.lower, base_problem.space.upper)
    reused = 0
    for y in near:
        bound, _ = dut._ball_bound(y)
        measured = dut._least_distance(dut.subspace.full(y)[0])
        assert bound <= measured + 1e-12
        reused += bound > 0.0
    assert reused >= 10


def test_probed_ends_certify_a_segment_without_geometry(base_problem):
    # IRPA's clearance probes (validity checker) hand their distances to the motion validator:
    # a segment whose probed ends' balls cover it is accepted with no sample and no new
    # distance query, and every such segment is free at dense points.
    validity, motion = base_problem.validity, base_problem.motion
    rng = np.random.default_rng(23)
    a = base_problem.space.sample_uniform(rng, 400)
    a = a[validity.is_valid(a)]
    a = a[validity.clearance(a) > 0.3][:20]
    assert len(a) >= 10
    u = rng.normal(size=a.shape)
    b = np.clip(a + 0.4 * u / np.linalg.norm(u, axis=1, keepdims=True), base_problem.space.lower,
                base_problem.space.upper)
    validity.clearance_and_inhibition(np.vstack([a, b]), 1.0)
    samples, clearances = motion.samples_checked, motion.clearances_checked
    accepted = motion.check_motions(a, b)
    assert accepted.sum() >= 10
    assert motion.clearances_reused >= 2 * accepted.sum()
    assert (motion.samples_checked, motion.clearances_checked) == (samples, clearances)
    for p, q in zip(a[accepted], b[accepted]):
        assert _dense_path_free(base_problem, np.stack([p, q]), spacing=0.005)


@pytest.mark.parametrize("joints", ["base", "arm", "all"])
def test_robot_spaces_measure_lengths_in_metres_and_radians(joints):
    # The robot's lengths are physical (docs/drake.md, "Lengths on the robot"): IRPA's shortest
    # step is the paper map's 0.5 (m or rad) on every robot problem, whatever the space's extent.
    from ptm_drake.planners.irpa import IRPAOptions
    from ptm_drake.systems.scene import make_scenario_drake_problem

    start = {"base": [3.0, 8.0, 0.0], "arm": list(FOLDED_ARM), "all": [3.0, 8.0, 0.0, *FOLDED_ARM]}[joints]
    goal = {"arm": list(FOLDED_ARM)}.get(joints)
    for problem in (make_scenario_drake_problem("paper-3d", joints=joints, goal=goal),
                    make_drake_problem(joints=joints, start=start, goal=start)):
        assert problem.space.length_unit == 1.0
        assert IRPAOptions().resolve(problem.space).step_min == 0.5


def test_probed_ends_leave_only_the_middle_to_sample():
    # A short segment longer than its probed ends' two balls samples only the stretch between
    # them: every accepted one is free at dense points, the verdicts are those of a validator
    # that does not know the ends' distances, and it samples fewer configurations.
    def problem():
        return make_drake_problem(joints="base", start=[3.0, 8.0, 0.0], goal=[11.0, 16.0, 1.0])

    probed, plain = problem(), problem()
    rng = np.random.default_rng(29)
    a = probed.space.sample_uniform(rng, 600)
    a = a[probed.validity.is_valid(a)]
    a = a[probed.validity.clearance(a) < 0.8][:80]  # near obstacles: some segments collide
    u = rng.normal(size=a.shape)
    b = np.clip(a + 1.5 * u / np.linalg.norm(u, axis=1, keepdims=True), probed.space.lower, probed.space.upper)
    keep = probed.validity.is_valid(b)
    a, b = a[keep], b[keep]
    probed.validity.clearance_and_inhibition(np.vstack([a, b]), 1.0)
    accepted = probed.motion.check_motions(a, b)
    assert plain.motion.check_motions(a, b).tolist() == accepted.tolist()
    assert 10 <= accepted.sum() < len(a)
    assert probed.motion.samples_checked < plain.motion.samples_checked
    for p, q in zip(a[accepted], b[accepted]):
        assert _dense_path_free(probed, np.stack([p, q]), spacing=0.005)


def test_a_segment_near_a_remembered_hit_stops_at_the_nearest_one(base_problem):
    # Remembered colliding samples are tried one at a time, the one nearest the segment first:
    # across box_3 (x in [26, 28]) the segment is rejected at that sample, after its two ends,
    # and the farther hint (in free space near its start) is never checked.
    motion = base_problem.motion
    motion._remember_hit(np.array([24.6, 10.4, 0.0]))  # 0.4 m off the segment, in free space
    motion._remember_hit(np.array([27.0, 10.05, 0.0]))  # inside box_3, 0.05 m off
    samples = motion.samples_checked
    assert not motion.check_motion([24.0, 10.0, 0.0], [30.0, 10.0, 0.0])
    assert motion.samples_checked - samples == 3


def test_irpa_on_the_robot_skips_the_dead_zone_pass_after_a_round_that_did_not_pay(paper_2d):
    # With an expensive validator refinement stops after a round that gained less than
    # EXPENSIVE_MIN_GAIN, and the dead-zone backtracking pass (more rounds) is not started then;
    # with a cheap one (the toy map) it still runs. Either path passes the motion validator.
    from ptm_drake.postprocess import EXPENSIVE_MIN_GAIN
    from ptm_drake.scenario import build_problem
    from ptm_drake.systems.scene import make_scenario_drake_problem

    robot = make_scenario_drake_problem("paper-2d", joints="base")
    result = make_planner("irpa", rng=0).solve(robot, TimeLimit(20.0))
    assert result.success
    lengths = result.extra["refine_lengths"]
    assert len(lengths) >= 2 and lengths[-2] - lengths[-1] < EXPENSIVE_MIN_GAIN * lengths[-2]
    assert "dead_zone_backtracking_lengths" not in result.extra
    assert robot.motion.check_motions(result.path[:-1], result.path[1:]).all()
    toy = build_problem(paper_2d)
    result = make_planner("irpa", rng=0).solve(toy, TimeLimit(20.0))
    assert result.success and "dead_zone_backtracking_lengths" in result.extra


def test_a_repeated_probe_asks_no_new_distance_query(base_problem):
    # IRPA probes the same state again when its goal-biased step from one node repeats: the
    # answer is remembered per state and band, with the same values.
    validity = base_problem.validity

    class Counting:
        def __init__(self, inner):
            self.inner, self.queries = inner, 0

        def CalcRobotClearance(self, q, influence):
            self.queries += 1
            return self.inner.CalcRobotClearance(q, influence)

    validity._distance = counting = Counting(validity._distance)
    x = np.array([[12.0, 9.0, 0.3], [30.0, 5.0, 1.0]])
    first = validity.clearance_and_inhibition(x, 1.0)
    assert counting.queries == 2
    again = validity.clearance_and_inhibition(x, 1.0)
    assert counting.queries == 2
    np.testing.assert_array_equal(first[0], again[0])
    np.testing.assert_array_equal(first[1], again[1])
    validity.clearance_and_inhibition(x[:1], 0.5)  # another band: asked again
    assert counting.queries == 3
