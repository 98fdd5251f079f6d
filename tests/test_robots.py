"""The arm descriptions, loader, cell and kinematics against independent computations."""

from __future__ import annotations

import re
import runpy
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import pytest

import robots
from robots.cell import load_cell
from robots.config import load_arm_config
from robots.errors import InvalidJointVector, LimitLooserThanUrdf, RobotConfigError, UnknownRobot
from robots.kinematics import Kinematics, T_base_lidar, fk, frame_jacobian

# The facts table (docs/abb-arm-facts.md): origin from parent [m], axis, limits [rad], speed [rad/s].
ABB_ORIGINS = np.array(
    [[0, 0, 0.495], [0.175, 0, 0], [0, 0, 0.900], [0, 0, 0.175], [0.960, 0, 0], [0.135, 0, 0]], dtype=float
)
ABB_AXES = "zyyxyx"
ABB_Q_MIN = np.array([-3.141, -1.570, -3.141, -6.981, -2.181, -6.981])
ABB_Q_MAX = np.array([3.141, 2.617, 1.308, 6.981, 2.094, 6.981])
ABB_V_MAX = np.array([3.054, 3.054, 3.054, 4.363, 4.363, 6.283])
ABB_CONFIG = Path(robots.__file__).parent / "abb_irb4600" / "config.toml"


def _rot(axis: str, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _homogeneous(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def abb_joint_frames(q: np.ndarray) -> list[np.ndarray]:
    """T_base_joint_k for k = 1..6 from the facts table alone (no Pinocchio)."""
    T = np.eye(4)
    frames = []
    for origin, axis, qk in zip(ABB_ORIGINS, ABB_AXES, q):
        T = T @ _homogeneous(np.eye(3), origin) @ _homogeneous(_rot(axis, qk), np.zeros(3))
        frames.append(T)
    return frames


def abb_tool0(q: np.ndarray) -> np.ndarray:
    """T_base_tool0: the flange (J6 frame) rotated by rpy (0, pi/2, 0)."""
    return abb_joint_frames(q)[-1] @ _homogeneous(_rot("y", np.pi / 2), np.zeros(3))


def mount_transform(xyz: list[float], rpy: list[float]) -> np.ndarray:
    """URDF convention: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    return _homogeneous(_rot("z", y) @ _rot("y", p) @ _rot("x", r), np.array(xyz))


@pytest.fixture(scope="module")
def abb_config_text() -> dict:
    with open(ABB_CONFIG, "rb") as f:
        return tomllib.load(f)


def _configurations(robot: robots.Robot, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(robot.limits.q_min, robot.limits.q_max, size=(n, robot.nq))


def test_abb_model_matches_facts_table(abb: robots.Robot) -> None:
    assert abb.joint_names == tuple(f"joint_{k}" for k in range(1, 7))
    urdf_model = pin.buildModelFromUrdf(str(abb.urdf_path))
    np.testing.assert_array_equal(urdf_model.lowerPositionLimit, ABB_Q_MIN)
    np.testing.assert_array_equal(urdf_model.upperPositionLimit, ABB_Q_MAX)
    np.testing.assert_array_equal(urdf_model.velocityLimit, ABB_V_MAX)


def test_abb_fk_matches_independent_product_of_transforms(abb: robots.Robot) -> None:
    qs = np.vstack([np.zeros(6), ABB_Q_MIN, ABB_Q_MAX, _configurations(abb, 12, seed=1)])
    kin = Kinematics(abb)
    for q in qs:
        expected = abb_joint_frames(q)
        for k, T_expected in enumerate(expected, start=1):
            np.testing.assert_allclose(kin.fk(q, f"joint_{k}"), T_expected, atol=1e-9, rtol=0)
        np.testing.assert_allclose(kin.fk(q, "flange"), expected[-1], atol=1e-9, rtol=0)
        np.testing.assert_allclose(kin.fk(q, "tool0"), abb_tool0(q), atol=1e-9, rtol=0)


def test_abb_wrist_centre_reach(abb: robots.Robot) -> None:
    shoulder_height = ABB_ORIGINS[0]
    # Stretched: upper arm horizontal (q2 = pi/2), forearm line J3 -> wrist centre along it.
    q3 = -np.arctan2(0.960, 0.175)
    q = np.array([0.3, np.pi / 2, q3, 0.0, 0.0, 0.0])
    assert np.all((q >= abb.limits.q_min) & (q <= abb.limits.q_max))
    p_wrist = abb_joint_frames(q)[4][:3, 3]
    reach = 0.175 + 0.900 + np.hypot(0.175, 0.960)
    assert reach == pytest.approx(2.051, abs=5e-4)
    assert np.linalg.norm(p_wrist - shoulder_height) == pytest.approx(reach, abs=1e-9)
    # From the J2 axis origin the wrist centre is at most a2 + sqrt(a3^2 + d4^2) away.
    p_j2 = abb_joint_frames(q)[1][:3, 3]
    assert np.linalg.norm(p_wrist - p_j2) == pytest.approx(reach - 0.175, abs=1e-9)
    # No configuration gets the wrist centre farther; the loaded reach sphere is that bound.
    p_all = np.array([abb_joint_frames(qk)[4][:3, 3] for qk in _configurations(abb, 2000, seed=2)])
    assert np.max(np.linalg.norm(p_all - shoulder_height, axis=1)) <= reach + 1e-12
    np.testing.assert_allclose(abb.reach.center_m, shoulder_height)
    assert abb.reach.radius_m >= reach - 1e-3
    assert abb.reach.radius_m == pytest.approx(reach, abs=1e-3)


def test_lidar_and_tcp_frames_come_from_the_config(abb: robots.Robot, abb_config_text: dict) -> None:
    lidar, gripper = abb_config_text["mount"]["lidar"], abb_config_text["gripper"]
    M_lidar = mount_transform(lidar["xyz_m"], lidar["rpy_rad"])
    M_tcp = mount_transform(gripper["xyz_m"], gripper["rpy_rad"])
    for q in _configurations(abb, 5, seed=3):
        np.testing.assert_allclose(T_base_lidar(abb, q), abb_tool0(q) @ M_lidar, atol=1e-9, rtol=0)
        np.testing.assert_allclose(fk(abb, q, "rope_tcp"), abb_tool0(q) @ M_tcp, atol=1e-9, rtol=0)


def test_lidar_axes_follow_the_scan_convention(abb: robots.Robot) -> None:
    R = np.linalg.inv(fk(abb, abb.q_observe, "tool0")) @ T_base_lidar(abb, abb.q_observe)
    x_t, y_t, z_t = np.eye(3)
    np.testing.assert_allclose(R[:3, :3], np.column_stack([-y_t, -z_t, x_t]), atol=1e-12)
    assert 0.1 <= np.linalg.norm(R[:3, 3]) <= 0.25  # beside the gripper on the tool plate


def test_edited_mount_moves_frame_and_its_geometry(abb_config_text: dict, tmp_path: Path) -> None:
    text = ABB_CONFIG.read_text()
    edited = text.replace("xyz_m = [0.0, 0.15, 0.06]", "xyz_m = [0.05, -0.20, 0.10]")
    assert edited != text
    path = tmp_path / "config.toml"
    path.write_text(edited)
    moved = robots.load("abb_irb4600", config=path)
    lidar = abb_config_text["mount"]["lidar"]
    M_lidar = mount_transform([0.05, -0.20, 0.10], lidar["rpy_rad"])
    q = _configurations(moved, 1, seed=4)[0]
    np.testing.assert_allclose(T_base_lidar(moved, q), abb_tool0(q) @ M_lidar, atol=1e-9, rtol=0)
    # The sensor's collision cylinder is centred on the lidar frame, in the URDF and after the move.
    data, geom_data = moved.model.createData(), moved.collision_model.createData()
    pin.updateGeometryPlacements(moved.model, data, moved.collision_model, geom_data, q)
    gid = moved.collision_model.getGeometryId("lidar_0")
    np.testing.assert_allclose(geom_data.oMg[gid].homogeneous, abb_tool0(q) @ M_lidar, atol=1e-9, rtol=0)


def _write_limits(tmp_path: Path, old: str, new: str) -> Path:
    text = ABB_CONFIG.read_text()
    assert old in text
    path = tmp_path / "config.toml"
    path.write_text(text.replace(old, new))
    return path


def test_config_velocity_looser_than_urdf_is_rejected(tmp_path: Path) -> None:
    path = _write_limits(tmp_path, "v_max = [1.5, 1.5, 1.5, 2.0, 2.0, 3.0]", "v_max = [1.5, 1.5, 3.2, 2.0, 2.0, 3.0]")
    with pytest.raises(LimitLooserThanUrdf) as info:
        robots.load("abb_irb4600", config=path)
    assert (info.value.joint, info.value.limit) == ("joint_3", "v_max")
    assert info.value.value == 3.2 and info.value.urdf_value == pytest.approx(3.054)
    assert "joint_3" in str(info.value) and "v_max" in str(info.value)


def test_config_position_limit_looser_than_urdf_is_rejected(tmp_path: Path) -> None:
    path = _write_limits(
        tmp_path,
        "j_max = [20.0, 20.0, 20.0, 30.0, 30.0, 40.0]",
        "j_max = [20.0, 20.0, 20.0, 30.0, 30.0, 40.0]\nq_max = [3.0, 2.0, 1.0, 6.0, 2.2, 6.0]",
    )
    with pytest.raises(LimitLooserThanUrdf) as info:
        robots.load("abb_irb4600", config=path)
    assert (info.value.joint, info.value.limit) == ("joint_5", "q_max")


def test_stricter_config_limits_are_applied(tmp_path: Path) -> None:
    path = _write_limits(
        tmp_path,
        "j_max = [20.0, 20.0, 20.0, 30.0, 30.0, 40.0]",
        "j_max = [20.0, 20.0, 20.0, 30.0, 30.0, 40.0]\nq_min = [-1.0, -1.0, -1.0, -3.0, -2.0, -3.0]",
    )
    strict = robots.load("abb_irb4600", config=path)
    np.testing.assert_array_equal(strict.limits.q_min, [-1.0, -1.0, -1.0, -3.0, -2.0, -3.0])
    np.testing.assert_array_equal(strict.model.lowerPositionLimit, strict.limits.q_min)
    np.testing.assert_array_equal(strict.limits.q_max, ABB_Q_MAX)


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ("a_max = [2.0, 2.0, 2.0, 3.0, 3.0, 4.0]", "a_max = [2.0, 2.0, 3.0, 3.0, 4.0]", "limits.a_max"),
        ("a_max = [2.0, 2.0, 2.0, 3.0, 3.0, 4.0]", "a_max = [2.0, 0.0, 2.0, 3.0, 3.0, 4.0]", "limits.a_max[1]"),
        ('tool_frame = "tool0"', 'tool_frame = "tool0"\ncolour = "red"', "model.colour"),
        ('parent = "tool0"', 'parent = "tool9"', "mount.lidar.parent"),
        ("bar_size_m = [0.10, 0.10, 0.38]", "bar_size_m = [0.10, 0.0, 0.38]", "gripper.bar_size_m[1]"),
        ("bar_size_m = [0.10, 0.10, 0.38]", "bar_size_m = [0.10, 0.10, 0.70]", "gripper.bar_size_m"),  # past the eye
        ("bar_size_m = [0.10, 0.10, 0.38]", "bar_size_m = [0.10, 0.10, 0.40]", "gripper.bar_size_m"),  # not the URDF's
        ("body_radius_m = 0.0435", "body_radius_m = 0.05", "mount.lidar.body_radius_m"),  # not the URDF's
        ("body_length_m = 0.074", "", "mount.lidar.body_length_m"),  # required
    ],
)
def test_malformed_config_is_rejected(tmp_path: Path, old: str, new: str, key: str) -> None:
    with pytest.raises(RobotConfigError) as info:
        robots.load("abb_irb4600", config=_write_limits(tmp_path, old, new))
    assert info.value.key == key


@pytest.mark.parametrize("name", robots.known_robots())
def test_every_arm_has_the_configured_gripper_bar_and_lidar_body(name: str) -> None:
    """Collision and visual geometry on the tool's joint: the bar a box of ``[gripper] bar_size_m`` from the
    tool frame out along its z, the lidar a cylinder of ``[mount.lidar]``'s size centred on its frame."""
    robot = robots.load(name)
    config = load_arm_config(Path(robots.__file__).parent / name / "config.toml")
    kin = Kinematics(robot)
    q = _configurations(robot, 1, seed=3)[0]
    T_base_tool = kin.placement(q, config.tcp.parent)
    T_base_lidar_frame = kin.placement(q, robot.lidar_frame)
    for geom in (robot.collision_model, robot.visual_model):
        data = geom.createData()
        kin.update_geometry(q, geom, data)
        by_name = {o.name: (o, data.oMg[i]) for i, o in enumerate(geom.geometryObjects)}
        bar, T_base_bar = by_name["gripper_0"]
        assert isinstance(bar.geometry, coal.Box) and robot.model.frames[bar.parentFrame].name == "gripper"
        np.testing.assert_allclose(2.0 * bar.geometry.halfSide, config.tcp.bar_size_m, atol=1e-12)
        M_tool_bar = T_base_tool.actInv(T_base_bar)
        np.testing.assert_allclose(M_tool_bar.translation, [0.0, 0.0, config.tcp.bar_size_m[2] / 2], atol=1e-9)
        np.testing.assert_allclose(M_tool_bar.rotation, np.eye(3), atol=1e-9)
        # The bar ends short of the rope's eye, on the TCP's axis.
        p_tool_tcp = T_base_tool.actInv(kin.placement(q, robot.tcp_frame).translation)
        assert config.tcp.bar_size_m[2] < p_tool_tcp[2]
        sensor, T_base_sensor = by_name[f"{robot.lidar_frame}_0"]
        assert isinstance(sensor.geometry, coal.Cylinder)
        assert sensor.geometry.radius == pytest.approx(config.lidar.body_radius_m, abs=1e-12)
        assert 2.0 * sensor.geometry.halfLength == pytest.approx(config.lidar.body_length_m, abs=1e-12)
        np.testing.assert_allclose(T_base_sensor.homogeneous, T_base_lidar_frame.homogeneous, atol=1e-9)


@pytest.mark.parametrize("name", robots.known_robots())
def test_the_visual_model_is_built_on_first_use_and_is_the_one_built_with_the_model(name: str) -> None:
    """``Robot.visual_model`` is built when first read (a plan never draws it), by the same steps as the
    model and its collision geometry: the same objects, on the same frames and joints of ``robot.model``,
    at the same placements, with the same shapes, as when all three are built together."""
    from robots.loader import _assembled

    robot = robots.load(name)
    assert "visual_model" not in vars(robot)  # not built by loading
    config = load_arm_config(Path(robots.__file__).parent / name / "config.toml")
    model, collision, visual = _assembled(config, robot.urdf_path, robot.package_dirs, visual=True)
    assert visual is not None and list(model.names) == list(robot.model.names)  # (then build_robot sets limits)
    assert [(f.name, f.parentJoint, f.parentFrame) for f in model.frames] == [
        (f.name, f.parentJoint, f.parentFrame) for f in robot.model.frames
    ]
    for f, g in zip(model.frames, robot.model.frames):
        np.testing.assert_array_equal(f.placement.homogeneous, g.placement.homogeneous)
    for lazy, together in ((robot.collision_model, collision), (robot.visual_model, visual)):
        assert [o.name for o in lazy.geometryObjects] == [o.name for o in together.geometryObjects]
        for a, b in zip(lazy.geometryObjects, together.geometryObjects):
            assert (a.parentJoint, a.parentFrame) == (b.parentJoint, b.parentFrame)
            assert robot.model.frames[a.parentFrame].name == model.frames[b.parentFrame].name
            np.testing.assert_array_equal(a.placement.homogeneous, b.placement.homogeneous)
            assert type(a.geometry) is type(b.geometry) and a.meshPath == b.meshPath
            np.testing.assert_array_equal(a.meshScale, b.meshScale)
            np.testing.assert_array_equal(a.meshColor, b.meshColor)
            assert a.geometry.computeVolume() == pytest.approx(b.geometry.computeVolume(), rel=1e-12)
    assert robot.visual_model is robot.visual_model  # built once


def test_abb_urdf_gripper_box_is_the_configs(abb_config_text: dict) -> None:
    """The ABB's URDF carries the bar and lidar itself: the same numbers as its config.toml."""
    urdf = ET.parse(Path(robots.__file__).parent / "abb_irb4600" / "irb4600_60_205.urdf").getroot()
    links = {link.get("name"): link for link in urdf.findall("link")}
    bar_size = abb_config_text["gripper"]["bar_size_m"]
    for tag in ("visual", "collision"):
        element = links["gripper"].find(tag)
        assert element is not None
        box, origin = element.find("geometry/box"), element.find("origin")
        assert box is not None and origin is not None
        np.testing.assert_allclose([float(v) for v in str(box.get("size")).split()], bar_size)
        np.testing.assert_allclose([float(v) for v in str(origin.get("xyz")).split()], [0, 0, bar_size[2] / 2])
        cylinder = links["lidar"].find(f"{tag}/geometry/cylinder")
        assert cylinder is not None
        assert float(str(cylinder.get("radius"))) == abb_config_text["mount"]["lidar"]["body_radius_m"]
        assert float(str(cylinder.get("length"))) == abb_config_text["mount"]["lidar"]["body_length_m"]


def test_config_limits_are_stricter_than_urdf(abb: robots.Robot) -> None:
    assert np.all(abb.limits.v_max <= ABB_V_MAX)
    assert np.all((abb.limits.a_max >= 2.0) & (abb.limits.a_max <= 4.0))
    assert np.all((abb.limits.j_max >= 20.0) & (abb.limits.j_max <= 40.0))


def test_unknown_robot_lists_known_ones() -> None:
    with pytest.raises(UnknownRobot) as info:
        robots.load("kuka_kr16")
    assert {"abb_irb4600", "ur10"} <= set(info.value.known)
    assert "abb_irb4600" in str(info.value) and "kuka_kr16" in str(info.value)


@pytest.mark.parametrize("bad", [np.zeros(5), np.zeros((6, 1)), np.array([0, 0, np.nan, 0, 0, 0])])
def test_kinematics_rejects_bad_joint_vectors(abb: robots.Robot, bad: np.ndarray) -> None:
    for call in (lambda: fk(abb, bad, "tool0"), lambda: frame_jacobian(abb, bad, "tool0")):
        with pytest.raises(InvalidJointVector):
            call()


def test_unknown_frame_is_named(abb: robots.Robot) -> None:
    with pytest.raises(KeyError, match="camera"):
        fk(abb, abb.q_observe, "camera")


def _finite_difference_jacobian(robot: robots.Robot, q: np.ndarray, frame: str, h: float = 1e-6) -> np.ndarray:
    """Central differences of FK: linear velocity of the origin, angular velocity, both in base axes."""
    J = np.zeros((6, robot.nq))
    for k in range(robot.nq):
        dq = np.zeros(robot.nq)
        dq[k] = h
        T_plus, T_minus = fk(robot, q + dq, frame), fk(robot, q - dq, frame)
        J[:3, k] = (T_plus[:3, 3] - T_minus[:3, 3]) / (2 * h)
        J[3:, k] = pin.log3(T_plus[:3, :3] @ T_minus[:3, :3].T) / (2 * h)
    return J


@pytest.mark.parametrize("name", ["abb_irb4600", "ur10"])
def test_jacobian_matches_finite_differences(name: str, abb: robots.Robot, ur10: robots.Robot) -> None:
    robot = abb if name == "abb_irb4600" else ur10
    for q in _configurations(robot, 5, seed=5):
        for frame in (robot.tool_frame, robot.lidar_frame, robot.tcp_frame):
            np.testing.assert_allclose(
                frame_jacobian(robot, q, frame), _finite_difference_jacobian(robot, q, frame), atol=1e-6, rtol=0
            )


def test_ur10_has_the_same_frames_as_the_abb(ur10: robots.Robot, abb_config_text: dict) -> None:
    with open(Path(robots.__file__).parent / "ur10" / "config.toml", "rb") as f:
        text = tomllib.load(f)
    M_lidar = mount_transform(text["mount"]["lidar"]["xyz_m"], text["mount"]["lidar"]["rpy_rad"])
    M_tcp = mount_transform(text["gripper"]["xyz_m"], text["gripper"]["rpy_rad"])
    for q in _configurations(ur10, 3, seed=6):
        T_tool = fk(ur10, q, "tool0")
        np.testing.assert_allclose(T_base_lidar(ur10, q), T_tool @ M_lidar, atol=1e-12)
        np.testing.assert_allclose(fk(ur10, q, "rope_tcp"), T_tool @ M_tcp, atol=1e-12)
    assert ur10.nq == 6 and ur10.limits.v_max.shape == (6,)
    assert len(ur10.collision_model.geometryObjects) > 0


def _urdf_chain(urdf: Path, tip: str) -> list[tuple[np.ndarray, np.ndarray | None]]:
    """(origin transform, revolute axis or None for fixed) of each joint from the root to link ``tip``,
    read straight from the URDF's XML."""
    joints = {j.find("child").get("link"): j for j in ET.parse(urdf).getroot().findall("joint")}
    chain = []
    link = tip
    while link in joints:
        joint = joints[link]
        origin = joint.find("origin")
        xyz = [float(v) for v in origin.get("xyz", "0 0 0").split()]
        rpy = [float(v) for v in origin.get("rpy", "0 0 0").split()]
        axis = joint.find("axis")
        revolute = joint.get("type") in ("revolute", "continuous")
        chain.append(
            (mount_transform(xyz, rpy), np.array([float(v) for v in axis.get("xyz").split()]) if revolute else None)
        )
        link = joint.find("parent").get("link")
    return chain[::-1]


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def test_ur10_fk_matches_its_urdf_chain(ur10: robots.Robot) -> None:
    chain = _urdf_chain(ur10.urdf_path, "tool0")
    assert sum(axis is not None for _, axis in chain) == 6
    for q in _configurations(ur10, 10, seed=7):
        T, k = np.eye(4), 0
        for origin, axis in chain:
            T = T @ origin
            if axis is not None:
                T = T @ _homogeneous(_axis_angle(axis, q[k]), np.zeros(3))
                k += 1
        np.testing.assert_allclose(fk(ur10, q, "tool0"), T, atol=1e-9, rtol=0)


def test_default_cell_numbers() -> None:
    cell = load_cell()
    assert cell.observe_height_m == 1.15
    assert cell.p_base_head_top[2] == pytest.approx(cell.quay.top_z_m + cell.bollard.height_m)
    assert cell.quay.contains_xy(cell.p_base_bollard[:2])
    # The quay box's top face is at the quay height and its edge towards the robot on the edge line.
    T, size = cell.quay.T_base_quay, cell.quay.size_m
    assert T[2, 3] + size[2] / 2 == pytest.approx(cell.quay.top_z_m)
    near_edge = T[:3, 3] - T[:3, 0] * size[0] / 2
    rel = near_edge[:2] - np.array(cell.quay.edge_point_xy_m)
    assert abs(float(rel @ np.array([-cell.quay.edge_direction[1], cell.quay.edge_direction[0]]))) < 1e-12


def test_cell_with_bollard_off_the_quay_is_rejected(tmp_path: Path) -> None:
    text = (Path(robots.__file__).parent / "cells" / "default.toml").read_text()
    path = tmp_path / "off.toml"
    path.write_text(re.sub(r"(?m)^base_xy_m = .*$", "base_xy_m = [0.40, 0.0]", text))
    with pytest.raises(RobotConfigError) as info:
        load_cell(path=path)
    assert info.value.key == "bollard.base_xy_m"


@pytest.mark.parametrize("name", robots.known_robots())
def test_stored_q_observe_puts_lidar_above_the_head_looking_down(name: str) -> None:
    robot = robots.load(name)
    cell = load_cell(robot.observe_cell)
    assert cell.name == load_arm_config(Path(robots.__file__).parent / name / "config.toml").observe_cell
    T = T_base_lidar(robot, robot.q_observe)
    y_lidar, z_base = T[:3, 1], np.array([0.0, 0.0, 1.0])
    assert float(-y_lidar @ z_base) < -np.cos(np.radians(0.1))  # -y_lidar straight down, within 0.1 deg
    np.testing.assert_allclose(T[:3, 3], cell.p_base_head_top + [0.0, 0.0, cell.observe_height_m], atol=1e-3)
    angle = np.linalg.norm(pin.log3(T[:3, :3].T @ cell.T_base_lidar_observe[:3, :3]))
    assert angle < np.radians(0.1)


def _cell_obstacles(cell) -> list[tuple[str, coal.CollisionGeometry, pin.SE3]]:
    """The quay box and the bollard as a box (head footprint x full height) on the quay."""
    bollard_size = np.array([*cell.bollard.head_size_m, cell.bollard.height_m])
    T_bollard = np.eye(4)
    T_bollard[:3, 3] = cell.p_base_bollard + [0.0, 0.0, cell.bollard.height_m / 2]
    return [
        ("quay", coal.Box(*cell.quay.size_m), pin.SE3(cell.quay.T_base_quay)),
        ("bollard", coal.Box(*bollard_size), pin.SE3(T_bollard)),
    ]


def _distances(robot: robots.Robot, q: np.ndarray, cell) -> dict[tuple[str, str], float]:
    """Distances [m] between every arm geometry and the cell's obstacles, and between arm geometries
    on joints that are neither the same nor adjacent (nor a pair the arm's configuration disables)."""
    geom = robot.collision_model.clone()
    n_robot = geom.ngeoms
    for name, shape, placement in _cell_obstacles(cell):
        geom.addGeometryObject(pin.GeometryObject(name, 0, 0, placement, shape))
    joint = [int(o.parentJoint) for o in geom.geometryObjects]
    model = robot.model
    link = [model.frames[int(o.parentFrame)].name for o in geom.geometryObjects]
    disabled = {frozenset(p) for p in robot.disabled_collision_pairs}
    for i in range(n_robot):
        for k in range(i + 1, geom.ngeoms):
            a, b = joint[i], joint[k]
            if k < n_robot and frozenset((link[i], link[k])) in disabled:
                continue
            if k >= n_robot or (a != b and model.parents[a] != b and model.parents[b] != a):
                if not (a == 0 and b == 0):
                    geom.addCollisionPair(pin.CollisionPair(i, k))
    data, geom_data = model.createData(), geom.createData()
    pin.computeDistances(model, data, geom, geom_data, q)
    names = [o.name for o in geom.geometryObjects]
    return {
        (names[p.first], names[p.second]): float(r.min_distance)
        for p, r in zip(geom.collisionPairs, geom_data.distanceResults)
    }


def test_observation_pose_is_clear_of_the_cell_and_itself(abb: robots.Robot) -> None:
    distances = _distances(abb, abb.q_observe, load_cell())
    assert any(n == ("gripper_0", "bollard") for n in distances)
    assert min(distances.values()) > 0.05, min(distances.items(), key=lambda kv: kv[1])


def test_collision_geometry_hits_the_quay_when_the_arm_reaches_down(abb: robots.Robot) -> None:
    """Upper arm tipped forward and down, forearm pointing down: the wrist dips under the quay top."""
    q = np.array([0.0, 2.0, -0.3, 0.0, 0.0, 0.0])
    p_wrist = abb_joint_frames(q)[4][:3, 3]
    cell = load_cell()
    assert p_wrist[2] < cell.quay.top_z_m - 0.3 and cell.quay.contains_xy(p_wrist[:2])
    distances = _distances(abb, q, cell)
    assert distances[("link_5_0", "quay")] <= 0.0
    assert distances[("link_2_0", "quay")] > 0.0  # the upper arm stays above the quay


def test_example_runs_and_round_trips(capsys: pytest.CaptureFixture[str]) -> None:
    example = runpy.run_path(str(Path(robots.__file__).parents[1] / "examples" / "fk_ik.py"), run_name="example")
    example["main"]("abb_irb4600")
    out = capsys.readouterr().out
    error = float(out.split("position error ")[1].split(" m")[0])
    assert error < 1e-6
