import numpy as np
import pytest
from pydrake.geometry import Meshcat

from ptm_drake.systems.collision import build_robot_diagram
from ptm_drake.systems.playback import base_path_positions, record_base_path
from ptm_drake.systems.robot import FOLDED_ARM, arm_position_indices, wheel_position_indices


def test_base_path_positions_put_the_base_where_asked():
    diagram, robot, _ = build_robot_diagram()
    plant = diagram.plant()
    path = np.array([[2.0, 2.0, 0.0], [5.0, 3.0, 0.5]])
    q = base_path_positions(plant, path)
    assert q.shape == (plant.num_positions(), 2)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q[:, 1])
    base = plant.GetJointByName("base_planar")
    assert np.allclose(base.get_translation(context), [5.0, 3.0])
    assert base.get_rotation(context) == pytest.approx(0.5)
    # 11 positions: the wheels stay at 0 and the arm folded, whatever the base does.
    np.testing.assert_array_equal(q[wheel_position_indices(plant, robot)], np.zeros((2, 2)))
    np.testing.assert_array_equal(q[arm_position_indices(plant, robot)], np.column_stack([FOLDED_ARM] * 2))
    np.testing.assert_array_equal(base_path_positions(plant, path, robot=robot), q)
    with pytest.raises(ValueError):
        base_path_positions(plant, np.zeros((3, 2)))


def test_recording_makes_a_static_page():
    meshcat = Meshcat()
    duration = record_base_path(np.array([[2.0, 2.0, 0.0], [7.0, 2.0, 0.0]]), meshcat=meshcat, speed=5.0)
    assert duration == pytest.approx(1.0)
    html = meshcat.StaticHtml()
    empty = Meshcat().StaticHtml()
    # The page carries the scene, the robot and the recorded poses on top of the viewer itself.
    assert len(html) > len(empty) + 50_000
