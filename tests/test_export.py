"""The arm as ROS 2 / MoveIt read it (``robots.export``): one tool definition in URDF and config, an SRDF that
Pinocchio's SRDF reader loads to the planner's own collision pairs, MoveIt's joint_limits.yaml."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

import robots
from planning.collision import build_scene
from robots.export import OBSERVE_STATE, export, main, sync_urdf_text

ARMS = ("abb_irb4600", "ur5", "ur10", "panda")
ABB_DIR = Path(robots.ROBOTS_DIR) / "abb_irb4600"


def _placement(model: pin.Model, q: np.ndarray, parent: str, frame: str) -> pin.SE3:
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    return data.oMf[model.getFrameId(parent)].actInv(data.oMf[model.getFrameId(frame)])


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Path]]:
    return {name: export(robots.load(name), tmp_path_factory.mktemp(name)) for name in ARMS}


def test_bundled_urdf_carries_the_configured_tool_frames() -> None:
    """The ABB's own URDF, read without the loader, holds the lidar and the rope TCP where config.toml puts
    them (the TCP the planner uses: 0.65 m out along tool z)."""
    with (ABB_DIR / "config.toml").open("rb") as fh:
        config = tomllib.load(fh)
    model = pin.buildModelFromUrdf(str(ABB_DIR / "irb4600_60_205.urdf"))
    q = pin.neutral(model)
    for table in (config["mount"]["lidar"], config["gripper"]):
        M = _placement(model, q, table["parent"], table["frame"])
        np.testing.assert_allclose(M.translation, table["xyz_m"], atol=1e-12)
        np.testing.assert_allclose(M.rotation, pin.rpy.rpyToMatrix(np.array(table["rpy_rad"])), atol=1e-12)
    assert config["gripper"]["xyz_m"][2] == pytest.approx(0.65)


def test_sync_urdf_is_a_fixed_point_and_only_touches_the_tool_joints(abb: robots.Robot) -> None:
    text = (ABB_DIR / "irb4600_60_205.urdf").read_text()
    assert sync_urdf_text(text, abb) == text
    moved = text.replace('<origin xyz="0 0 0.65" rpy="0 0 0"/>', '<origin xyz="0 0 0.45" rpy="0 0 0"/>')
    assert moved != text
    assert sync_urdf_text(moved, abb) == text


@pytest.mark.parametrize("name", ARMS)
def test_exported_urdf_has_the_planners_frames(name: str, exported: dict[str, dict[str, Path]]) -> None:
    robot = robots.load(name)
    model = pin.buildModelFromUrdf(str(exported[name]["urdf"]))
    rng = np.random.default_rng(1)
    for _ in range(3):
        q_arm = rng.uniform(robot.limits.q_min, robot.limits.q_max)
        q_full = pin.neutral(model)
        for joint, value in zip(robot.joint_names, q_arm):
            q_full[model.joints[model.getJointId(joint)].idx_q] = value
        for frame in (robot.lidar_frame, robot.tcp_frame):
            expected = _placement(robot.model, q_arm, robot.tool_frame, frame)
            got = _placement(model, q_full, robot.tool_frame, frame)
            np.testing.assert_allclose(got.homogeneous, expected.homogeneous, atol=1e-10)
            data, data_r = model.createData(), robot.model.createData()
            pin.framesForwardKinematics(model, data, q_full)
            pin.framesForwardKinematics(robot.model, data_r, q_arm)
            np.testing.assert_allclose(
                data.oMf[model.getFrameId(frame)].homogeneous,
                data_r.oMf[robot.frame_id(frame)].homogeneous,
                atol=1e-10,
            )


@pytest.mark.parametrize("name", ARMS)
def test_srdf_loads_through_pinocchio_to_the_planners_collision_pairs(
    name: str, exported: dict[str, dict[str, Path]]
) -> None:
    robot = robots.load(name)
    files = exported[name]
    model = pin.buildModelFromUrdf(str(files["urdf"]))
    geom = pin.buildGeomFromUrdf(
        model, str(files["urdf"]), pin.GeometryType.COLLISION, package_dirs=list(robot.package_dirs)
    )
    geom.addAllCollisionPairs()
    n_all = len(geom.collisionPairs)
    pin.removeCollisionPairs(model, geom, str(files["srdf"]))
    link = {o.name: model.frames[o.parentFrame].name for o in geom.geometryObjects}
    kept = {
        frozenset((link[geom.geometryObjects[p.first].name], link[geom.geometryObjects[p.second].name]))
        for p in geom.collisionPairs
    }
    planner = build_scene(robot, [], 0.0, 0.0)
    link_r = {o.name: robot.model.frames[o.parentFrame].name for o in robot.collision_model.geometryObjects}
    checked = {frozenset((link_r[a], link_r[b])) for a, b in planner.pair_names}
    assert len(geom.collisionPairs) < n_all
    assert kept == checked
    for pair in robot.disabled_collision_pairs:
        assert frozenset(pair) not in kept
    pin.loadReferenceConfigurations(model, str(files["srdf"]))
    q_ref = model.referenceConfigurations[OBSERVE_STATE]
    idx = [model.joints[model.getJointId(j)].idx_q for j in robot.joint_names]
    np.testing.assert_allclose(q_ref[idx], robot.q_observe, atol=1e-12)


@pytest.mark.parametrize("name", ARMS)
def test_joint_limits_yaml_is_moveits_format_and_within_the_urdf(
    name: str, exported: dict[str, dict[str, Path]]
) -> None:
    robot = robots.load(name)
    doc = yaml.safe_load(exported[name]["joint_limits"].read_text())
    urdf = pin.buildModelFromUrdf(str(robot.urdf_path))
    assert list(doc["joint_limits"]) == list(robot.joint_names)
    for j, joint in enumerate(robot.joint_names):
        entry = doc["joint_limits"][joint]
        for key in ("has_position_limits", "has_velocity_limits", "has_acceleration_limits", "has_jerk_limits"):
            assert entry[key] is True
        assert entry["max_velocity"] == pytest.approx(robot.limits.v_max[j])
        assert entry["max_acceleration"] == pytest.approx(robot.limits.a_max[j])
        assert entry["max_jerk"] == pytest.approx(robot.limits.j_max[j])
        i = urdf.joints[urdf.getJointId(joint)].idx_q
        assert 0.0 < entry["max_velocity"] <= urdf.velocityLimit[i]
        assert urdf.lowerPositionLimit[i] <= entry["min_position"] < entry["max_position"] <= urdf.upperPositionLimit[i]


def test_export_command_and_its_refusals(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--robot", "ur5", "--out", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["joint_limits.yaml", "ur5.srdf", "ur5.urdf"]
    assert main(["--robot", "kuka", "--out", str(tmp_path / "x")]) == 2
    assert main(["--robot", "ur10", "--sync-urdf"]) == 2  # its URDF belongs to example-robot-data
    err = capsys.readouterr().err
    assert "unknown robot 'kuka'" in err and "comes from a package" in err
    assert not (tmp_path / "x").exists()
