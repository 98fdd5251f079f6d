"""The rope gripper's bar and the lidar's body as geometry, from the arm's ``config.toml``.

One definition for every arm: ``[gripper] bar_size_m`` and ``[mount.lidar] body_radius_m`` /
``body_length_m``. An arm whose URDF has no ``gripper`` link (the example-robot-data arms) gets the bar as
a ``coal.Box`` and the lidar as a ``coal.Cylinder``, in both the collision and the visual model, on the
tool frame's joint; an arm whose URDF has them (the ABB) is checked to carry the configured sizes and
placements, so the URDF and the planner never describe different tools.
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin

from robots.config import ArmConfig
from robots.errors import RobotConfigError

GRIPPER_LINK = "gripper"  # link (frame) name of the gripper's bar, as in the ABB's URDF
BAR_COLOUR = (0.25, 0.25, 0.25, 1.0)  # RGBA, the URDF's dark_grey
LIDAR_COLOUR = (0.1, 0.1, 0.1, 1.0)  # RGBA, the URDF's sensor_black
_TOL_M = 1e-9  # [m] agreement between URDF and configuration


def bar_placement(config: ArmConfig) -> tuple[np.ndarray, pin.SE3]:
    """The bar's box size (3,) [m] and its centre's placement ``M_parent_bar`` in ``[gripper] parent``."""
    size = np.array(config.tcp.bar_size_m, dtype=float)
    return size, pin.SE3(np.eye(3), np.array([0.0, 0.0, size[2] / 2.0]))


def _same(a: pin.SE3, b: pin.SE3) -> bool:
    """Placements equal to ``_TOL_M`` [m] in translation and ``_TOL_M`` [rad-ish] in rotation entries."""
    return bool(
        np.allclose(a.translation, b.translation, atol=_TOL_M, rtol=0.0)
        and np.allclose(a.rotation, b.rotation, atol=_TOL_M, rtol=0.0)
    )


def _objects_on(geom: pin.GeometryModel, model: pin.Model, frame: str) -> list[pin.GeometryObject]:
    return [o for o in geom.geometryObjects if model.frames[int(o.parentFrame)].name == frame]


def _check_box(config: ArmConfig, model: pin.Model, geom: pin.GeometryModel, kind: str) -> None:
    """The URDF's gripper link has exactly the configured box, at the configured place."""
    size, M_parent_bar = bar_placement(config)
    parent = model.frames[model.getFrameId(config.tcp.parent)]
    found = _objects_on(geom, model, GRIPPER_LINK)
    if len(found) != 1 or not isinstance(found[0].geometry, coal.Box):
        raise RobotConfigError(
            config.path,
            "gripper.bar_size_m",
            f"the URDF's {GRIPPER_LINK!r} link needs one {kind} box, has {len(found)}",
        )
    obj = found[0]
    urdf_size = 2.0 * np.asarray(obj.geometry.halfSide, dtype=float)
    if obj.parentJoint != parent.parentJoint or not np.allclose(urdf_size, size, atol=_TOL_M, rtol=0.0):
        raise RobotConfigError(
            config.path,
            "gripper.bar_size_m",
            f"the URDF's {kind} box is {urdf_size.tolist()} m but the configuration says {size.tolist()} m",
        )
    M_parent_urdf = parent.placement.actInv(obj.placement)
    if not _same(M_parent_urdf, M_parent_bar):
        raise RobotConfigError(
            config.path,
            "gripper.bar_size_m",
            f"the URDF's {kind} box is centred at {M_parent_urdf.translation.tolist()} m in "
            f"{config.tcp.parent!r}, not {M_parent_bar.translation.tolist()} m",
        )


def _check_cylinder(config: ArmConfig, model: pin.Model, geom: pin.GeometryModel, kind: str) -> None:
    """The URDF's lidar link has exactly the configured cylinder, centred on the lidar frame."""
    mount = config.lidar
    frame = model.frames[model.getFrameId(mount.frame)]
    found = _objects_on(geom, model, mount.frame)
    if len(found) != 1 or not isinstance(found[0].geometry, coal.Cylinder):
        raise RobotConfigError(
            config.path, "mount.lidar.body_radius_m", f"the URDF's {mount.frame!r} link needs one {kind} cylinder"
        )
    obj = found[0]
    radius, length = float(obj.geometry.radius), 2.0 * float(obj.geometry.halfLength)
    centred = _same(frame.placement.actInv(obj.placement), pin.SE3.Identity())
    if abs(radius - mount.body_radius_m) > _TOL_M or abs(length - mount.body_length_m) > _TOL_M or not centred:
        raise RobotConfigError(
            config.path,
            "mount.lidar.body_radius_m",
            f"the URDF's {kind} cylinder (radius {radius:g} m, length {length:g} m) is not the configured one "
            f"(radius {mount.body_radius_m:g} m, length {mount.body_length_m:g} m, centred on {mount.frame!r})",
        )


def add_tool_bodies(
    config: ArmConfig, model: pin.Model, collision: pin.GeometryModel, visual: pin.GeometryModel | None
) -> None:
    """Give the gripper's bar and the lidar their configured geometry in ``collision`` and ``visual``
    (None: the visual geometry is not built now; see ``robots.loader.build_robot``).

    Call after the lidar and TCP frames are mounted. Without a ``gripper`` link in the URDF, a ``gripper``
    frame is added at ``[gripper] parent`` with the box ``gripper_0`` on it, and the cylinder ``lidar_0`` on
    the lidar frame (names as Pinocchio gives a URDF's geometry); with one, both are checked instead.
    """
    groups = ((collision, "collision"),) + (((visual, "visual"),) if visual is not None else ())
    if model.existFrame(GRIPPER_LINK):
        for geom, kind in groups:
            _check_box(config, model, geom, kind)
            _check_cylinder(config, model, geom, kind)
        return
    parent_id = model.getFrameId(config.tcp.parent)
    parent = model.frames[parent_id]
    gripper_id = model.addFrame(
        pin.Frame(GRIPPER_LINK, parent.parentJoint, parent_id, parent.placement, pin.FrameType.BODY), False
    )
    size, M_parent_bar = bar_placement(config)
    lidar_id = model.getFrameId(config.lidar.frame)
    lidar = model.frames[lidar_id]
    for geom, _ in groups:
        if _objects_on(geom, model, config.lidar.frame):
            raise RobotConfigError(
                config.path, "mount.lidar.frame", f"the URDF has lidar geometry but no {GRIPPER_LINK!r} link"
            )
        bar = pin.GeometryObject(
            f"{GRIPPER_LINK}_0", parent.parentJoint, gripper_id, parent.placement * M_parent_bar, coal.Box(*size)
        )
        bar.meshColor = np.array(BAR_COLOUR)
        geom.addGeometryObject(bar)
        body = coal.Cylinder(config.lidar.body_radius_m, config.lidar.body_length_m)
        sensor = pin.GeometryObject(f"{config.lidar.frame}_0", lidar.parentJoint, lidar_id, lidar.placement, body)
        sensor.meshColor = np.array(LIDAR_COLOUR)
        geom.addGeometryObject(sensor)
