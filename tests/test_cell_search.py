"""Before a track the loop looks again at a candidate the detector rejected near the edge of its field of
view: a bollard the surge moved along the quay is seen only partly from the observation pose (its rim cut
by the top beam), so the arm shifts the lidar over it, at the same height, and the full view is accepted."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import robots
from mooring.cell.__main__ import main
from mooring.cell.config import LoopConfig
from mooring.cell.motion import OnlinePlacement
from mooring.cell.run import look_shift_base
from planning.collision import build_scene, check_path
from planning.config import load_config
from planning.obstacles import cell_obstacles
from planning.task import nominal_bollard, nominal_task
from robots.cell import load_cell
from robots.ik import IkSolver
from robots.kinematics import Kinematics


@pytest.fixture(scope="module")
def setting():
    robot = robots.load("abb_irb4600")
    cell = load_cell()
    return robot, cell, load_config(), nominal_bollard(cell)


def _tcp(op: OnlinePlacement, q: np.ndarray) -> pin.SE3:
    return Kinematics(op.robot).placement(q, op.robot.tcp_frame)


def test_look_shift_is_the_offset_across_the_down_axis_made_horizontal() -> None:
    T_base_lidar = np.eye(4)
    T_base_lidar[:3, :3] = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # lidar -y = base -z
    T_base_lidar[:3, 3] = [1.0, 0.0, 0.7]
    shift = look_shift_base(T_base_lidar, np.array([0.2, -1.2, 0.3]))
    assert shift == pytest.approx([0.2, -0.3, 0.0])  # depth along the down axis is not a shift


def test_look_moves_the_lidar_horizontally_while_waiting(setting) -> None:
    robot, cell, planning, bollard = setting
    loop = LoopConfig(search_radius_m=0.0)  # the look alone (no search taking over when nothing is seen)
    op = OnlinePlacement(robot, cell, bollard, planning, loop, robot.q_observe)
    T0 = _tcp(op, robot.q_observe)
    assert not op.look(robot.q_observe, np.array([0.05, 0.0, 0.0]))  # below look_min_shift_m: stays
    assert op.look(robot.q_observe, np.array([0.0, 0.3, 0.4]))  # z of the shift is ignored
    assert not op.look(robot.q_observe, np.array([0.0, 0.33, 0.0]))  # within look_min_shift_m of that look
    for _ in range(int(2.0 / loop.dt_s)):
        op.step(None)
    assert op.phase == "wait" and op.result.outcome is None  # the look restarted the wait for a bollard
    T1 = _tcp(op, op.state[0])
    assert T1.translation - T0.translation == pytest.approx([0.0, 0.3, 0.0], abs=1e-4)
    assert np.allclose(T1.rotation, T0.rotation, atol=1e-6)
    assert np.abs(op.state[1]).max() < 1e-6  # at rest there


def test_a_look_move_into_the_nominal_bollard_stops_short_of_it(setting) -> None:
    """Before a track there is no prediction to check against: the look moves are checked against the
    cell's nominal bollard and quay, and each sample must leave room to brake; a look target inside the
    head stops the arm, and the whole commanded path, brake included, stays outside the padding."""
    robot, cell, planning, bollard = setting
    loop = LoopConfig()
    op = OnlinePlacement(robot, cell, bollard, planning, loop, robot.q_observe)
    T0 = _tcp(op, robot.q_observe)
    inside = pin.SE3(T0.rotation, cell.p_base_head_top - np.array([0.0, 0.0, 0.4]))  # the gripper through the head
    op.q_look = IkSolver(robot, robot.tcp_frame).solve(inside, robot.q_observe).q
    op.p_look = inside.translation
    q = [robot.q_observe]
    while op.phase != "done" and op.t_s < 10.0:
        q.append(op.step(None).q)
    assert op.result.outcome == "aborted"
    assert "'bollard'" in (op.result.reason or "") and "no bollard seen" not in (op.result.reason or "")
    assert op.phase == "done" and np.abs(op.state[1]).max() < 1e-9  # braked to rest within the limits
    scene = build_scene(robot, cell_obstacles(nominal_task(cell, 0.01), cell), planning.collision_padding_m, 0.005)
    summary = check_path(scene, np.array(q), loop.dt_s)  # planning's own check of the path as commanded
    assert summary.min_distance_m >= planning.collision_padding_m


def test_look_is_ignored_once_tracking(setting) -> None:
    robot, cell, planning, bollard = setting
    op = OnlinePlacement(robot, cell, bollard, planning, LoopConfig(), robot.q_observe)
    op.phase = "approach"
    assert not op.look(robot.q_observe, np.array([0.0, 0.3, 0.0])) and op.q_look is None


def test_bollard_moved_along_the_quay_is_found_by_looking_again(tmp_path: Path) -> None:
    """The ship surged 0.35 m: from the observation pose the head top's rim is cut by the field of view
    and rejected; without the look the loop aborted with 'no bollard seen' (exit 4), with it it places."""
    motion = tmp_path / "surge.csv"
    motion.write_text("t_s,surge_m,sway_m,heave_m,roll_rad,pitch_rad,yaw_rad\n0,-0.35,0,0,0,0,0\n60,-0.35,0,0,0,0,0\n")
    out = tmp_path / "cell.json"
    code = main(["--source", "sim", "--motion", str(motion), "--method", "3dfm", "--json", str(out)])
    log = json.loads(out.read_text())
    first = log["frames"][0]
    assert not first["found"] and "rim" in first["reason"]  # the partial view is rejected, as it should be
    assert code == 0 and log["outcome"] == "placed", log["reason"]
    p_true = np.array(log["bollard_true"]["p_top_base"][0])
    assert abs(p_true[1]) > 0.3  # the bollard did stand off its nominal place along the quay


def test_nothing_seen_makes_a_bounded_collision_checked_search(setting) -> None:
    """No bollard in view before a track: the arm looks along the lidar's narrow field of view at the
    search's steps, either side, out to the radius, each look a checked move watched for the dwell; then
    the attempt aborts, saying how far it searched, and the arm returns."""
    robot, cell, planning, bollard = setting
    loop = LoopConfig(search_radius_m=0.6, search_step_m=0.3, search_dwell_s=0.3)
    op = OnlinePlacement(robot, cell, bollard, planning, loop, robot.q_observe)
    T0 = _tcp(op, robot.q_observe)
    reached = []
    while op.phase != "done" and op.t_s < 40.0:
        op.step(None)
        if op.phase == "wait" and op.q_look is not None and np.abs(op.state[1]).max() < 1e-9:
            shift = _tcp(op, op.state[0]).translation - T0.translation
            if not reached or np.linalg.norm(shift - reached[-1]) > 1e-3:
                reached.append(shift)
    looks = [e for _, e in op.result.events if "to search" in e]
    assert len(looks) == 4  # 0.3 and 0.6 m on either side
    assert len(reached) == 4 and all(abs(r[2]) < 1e-4 for r in reached)
    assert sorted(round(float(np.linalg.norm(r)), 3) for r in reached) == [0.3, 0.3, 0.6, 0.6]
    assert op.result.outcome == "aborted" and "no bollard seen in 5 looks out to 0.60 m" in (op.result.reason or "")
