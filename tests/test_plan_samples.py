"""Every bundled real scan, end to end: a verified plan, re-checked here without the planner's own checks.

For each scan of data/scans (MFCM and 3DFM), the app's pipeline must yield a plan; the returned samples
are then checked independently: joint limits from finite differences of q at dt (not the planner's qd/qdd),
the TCP by Pinocchio's FK of every sample on a straight line along the bollard's axis during the descent
(<= 2 mm), and no collision of the arm's links with the bollard and the quay (Pinocchio/coal on every 4th
sample, the planner's own obstacles and padding).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from mooring.joints_csv import read_joints_csv
from mooring.pipeline import MooringPipeline
from perception.io import read_pcd
from planning.obstacles import cell_obstacles
from planning.task import PlacementTask

ROOT = Path(__file__).resolve().parents[1]
SCANS = sorted((ROOT / "data" / "scans").glob("point_cloud_*.pcd"), key=lambda p: int(p.stem.split("_")[-1]))


@pytest.fixture(scope="module")
def pipeline() -> MooringPipeline:
    return MooringPipeline.from_config()


def _differences(q: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    # The arm rests before and after: pad with the end samples.
    qp = np.vstack([q[:1]] * 3 + [q] + [q[-1:]] * 3)
    v = np.diff(qp, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    j = np.diff(a, axis=0) / dt
    return v, a, j


@pytest.mark.parametrize("method", ["mfcm", "3dfm"])
@pytest.mark.parametrize("scan_path", SCANS, ids=[p.stem for p in SCANS])
def test_every_bundled_scan_gets_a_plan_that_passes_independent_checks(
    pipeline: MooringPipeline, scan_path: Path, method: str
) -> None:
    robot = pipeline.robot
    q_scan = read_joints_csv(scan_path.parent / "joints.csv", scan_path, robot.name, robot.nq)
    result = pipeline.run(read_pcd(scan_path), q_scan, method)
    assert result.detection.found, result.detection.reason
    assert result.plan is not None, str(result.plan_error)
    traj = result.plan.trajectory
    q, dt = traj.q, traj.dt_s
    lim = robot.limits
    slack = 1e-6
    assert np.all(q >= lim.q_min - 1e-9) and np.all(q <= lim.q_max + 1e-9)
    v, a, j = _differences(q, dt)
    assert np.all(np.abs(v) <= lim.v_max * (1 + slack))
    assert np.all(np.abs(a) <= lim.a_max * (1 + slack))
    assert np.all(np.abs(j) <= lim.j_max * (1 + slack))
    assert np.allclose(q[0], q_scan, atol=1e-9)

    # The descent: the TCP on a straight line along the bollard's axis.
    model, data = robot.model, robot.model.createData()
    tcp = robot.frame_id(robot.tcp_frame)
    start, stop = traj.phases["descend"]
    p_tcp = []
    for qk in q[start:stop]:
        pin.framesForwardKinematics(model, data, qk)
        p_tcp.append(data.oMf[tcp].translation.copy())
    p_tcp = np.array(p_tcp)
    up = result.target.up_base
    axis_point = result.target.p_base_axis_top
    off_axis = (p_tcp - axis_point) - np.outer((p_tcp - axis_point) @ up, up)
    assert np.linalg.norm(off_axis, axis=1).max() <= 0.002
    assert (p_tcp[-1] - p_tcp[0]) @ up < -0.1  # it went down along the axis

    # No collision with the bollard or the quay.
    task = PlacementTask(
        p_base_top=result.target.p_base_axis_top,
        up_base=up,
        bollard=pipeline.geometry,
        sigma_m=float(result.detection.sigma_m),
    )
    geom = robot.collision_model.clone()
    n_robot = geom.ngeoms
    for ob in cell_obstacles(task, pipeline.cell):
        geom.addGeometryObject(pin.GeometryObject(ob.name, 0, 0, ob.T_base_obstacle, ob.shape))
    for i in range(n_robot):
        if geom.geometryObjects[i].parentJoint == 0:
            continue
        for k in range(n_robot, geom.ngeoms):
            geom.addCollisionPair(pin.CollisionPair(i, k))
    gdata = geom.createData()
    for qk in q[::4]:
        assert not pin.computeCollisions(model, data, geom, gdata, qk, True)
