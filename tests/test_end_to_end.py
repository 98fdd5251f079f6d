"""Robot to perception and back: a bollard placed in the default cell's base frame, scanned by the lidar
at the arm's observation pose (forward kinematics), detected and mapped to the base frame exactly as the
application does (``MooringPipeline.perceive`` / ``.to_base`` / ``.run``).

The simulated world is the robot's base frame (z up): the quay is the cell's quay box, the bollard stands
on its top. The truth is the CAD head top's centroid under the placed pose.
"""

from __future__ import annotations

import numpy as np
import pytest

import robots
from mooring.pipeline import MooringPipeline
from perception.model import BollardModel
from perception.scan import Scan
from perception.sim import SimConfig, SimScene, T_world_bollard_upright, bollard_mesh, box, simulate
from robots.cell import Cell, load_cell
from robots.kinematics import T_base_lidar
from robots.robot import Robot

# Tolerances on the head-top centroid in the base frame [m]. 3DFM: the robot issue's 1 cm (measured on 12
# placements and noise seeds with the default 12 mm range noise: max 7.1 mm); without noise 0.4 mm (the
# frame chain itself). MFCM: its template is the real replica's head, not the CAD's, a systematic offset of
# about 5 mm even without noise (12 noisy placements: 4.5-8.3 mm), so it gets 1.5 cm.
TOL_NOISELESS_3DFM_M = 0.002
TOL_3DFM_M = 0.010
TOL_MFCM_M = 0.015
TOL_UP_DEG = 5.0
DISPLACED_XY_M = (0.08, -0.06)  # 10 cm from the nominal place


@pytest.fixture(scope="module")
def app() -> MooringPipeline:
    return MooringPipeline.from_config()


@pytest.fixture(scope="module")
def robot() -> Robot:
    return robots.load("abb_irb4600")


@pytest.fixture(scope="module")
def cell() -> Cell:
    return load_cell()


@pytest.fixture(scope="module")
def T_base_lidar_observe(robot: Robot) -> np.ndarray:
    return T_base_lidar(robot, robot.q_observe)


def scan_of_bollard(
    cell: Cell,
    model: BollardModel,
    T_base_lidar_scan: np.ndarray,
    offset_xy: tuple[float, float],
    yaw_rad: float,
    sigma_m: float,
    seed: int,
) -> tuple[Scan, np.ndarray, np.ndarray]:
    """A scan of the bollard standing on the quay ``offset_xy`` [m] from its nominal place; returns the
    scan and the true head-top centroid and axis top in the base frame [m]."""
    quay = cell.quay
    quay_box = box(quay.T_base_quay[:3, 3], quay.size_m, quay.T_base_quay[:3, :3], name="quay")
    T_base_bollard = T_world_bollard_upright(cell.p_base_bollard + np.array([*offset_xy, 0.0]), yaw_rad)
    scene = SimScene((quay_box, bollard_mesh(model, T_base_bollard)))
    scan = simulate(scene, T_base_lidar_scan, SimConfig(range_sigma_m=sigma_m), np.random.default_rng(seed))
    R, t = T_base_bollard[:3, :3], T_base_bollard[:3, 3]
    axis_top = R @ np.array([model.top_centroid[0], model.height_m, model.top_centroid[2]]) + t
    return scan, R @ model.top_centroid + t, axis_top


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1.0, 1.0))))


def test_observation_pose_looks_down_at_the_nominal_bollard(cell: Cell, T_base_lidar_observe: np.ndarray) -> None:
    """The premise of the scans below: FK at q_observe puts the lidar's -y straight down over the bollard."""
    np.testing.assert_allclose(T_base_lidar_observe[:3, 1], [0.0, 0.0, 1.0], atol=1e-3)
    np.testing.assert_allclose(T_base_lidar_observe[:2, 3], cell.p_base_bollard[:2], atol=0.01)


@pytest.mark.parametrize("offset_xy", [(0.0, 0.0), DISPLACED_XY_M], ids=["nominal", "displaced"])
def test_noiseless_3dfm_recovers_the_base_frame_centroid(
    app: MooringPipeline, robot: Robot, cell: Cell, T_base_lidar_observe: np.ndarray, offset_xy
) -> None:
    scan, p_true, axis_top = scan_of_bollard(cell, app.perception.model, T_base_lidar_observe, offset_xy, 0.6, 0.0, 0)
    det = app.perceive(scan, "3dfm")
    assert det.found, det.reason
    target = app.to_base(det, robot.q_observe)
    assert np.linalg.norm(target.p_base - p_true) < TOL_NOISELESS_3DFM_M
    assert np.linalg.norm(target.p_base_axis_top - axis_top) < TOL_NOISELESS_3DFM_M
    assert angle_deg(target.up_base, np.array([0.0, 0.0, 1.0])) < 0.5
    np.testing.assert_allclose(target.T_base_lidar, T_base_lidar_observe, atol=1e-12)


@pytest.mark.parametrize("method, tol", [("3dfm", TOL_3DFM_M), ("mfcm", TOL_MFCM_M)])
@pytest.mark.parametrize(
    "offset_xy, yaw_rad, seed", [((0.0, 0.0), 0.0, 1), (DISPLACED_XY_M, 0.6, 2)], ids=["nominal", "displaced"]
)
def test_noisy_scan_recovers_the_base_frame_centroid(
    app: MooringPipeline,
    robot: Robot,
    cell: Cell,
    T_base_lidar_observe: np.ndarray,
    method: str,
    tol: float,
    offset_xy,
    yaw_rad: float,
    seed: int,
) -> None:
    scan, p_true, _ = scan_of_bollard(
        cell, app.perception.model, T_base_lidar_observe, offset_xy, yaw_rad, SimConfig().range_sigma_m, seed
    )
    det = app.perceive(scan, method)
    assert det.found, det.reason
    target = app.to_base(det, robot.q_observe)
    assert np.linalg.norm(target.p_base - p_true) < tol
    assert angle_deg(target.up_base, np.array([0.0, 0.0, 1.0])) < TOL_UP_DEG


def test_full_run_yields_a_verified_plan(app: MooringPipeline, cell: Cell, T_base_lidar_observe: np.ndarray) -> None:
    scan, p_true, _ = scan_of_bollard(
        cell, app.perception.model, T_base_lidar_observe, DISPLACED_XY_M, 0.3, SimConfig().range_sigma_m, 3
    )
    result = app.run(scan)
    assert result.detection.found, result.detection.reason
    assert result.method == app.config.app.method
    assert np.linalg.norm(result.target.p_base - p_true) < max(TOL_3DFM_M, TOL_MFCM_M)
    assert result.plan_error is None, str(result.plan_error)
    assert result.plan is not None, str(result.plan_error)
    traj = result.plan.trajectory
    assert traj is not None and len(traj.t) > 1
    np.testing.assert_allclose(traj.q[0], app.robot.q_observe, atol=1e-6)  # it starts where the scan was taken
