"""Build a ``Robot`` from an arm's ``config.toml``: URDF models, mounted frames, checked limits, reach."""

from __future__ import annotations

import importlib.metadata
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pinocchio as pin

from robots.config import ArmConfig, FrameMount, ReachConfig
from robots.errors import LimitLooserThanUrdf, ModelSourceNotFound, RobotConfigError
from robots.kinematics import Kinematics, outside_limits
from robots.robot import JointLimits, Reach, Robot
from robots.tool_bodies import add_tool_bodies

ERD_DISTRIBUTION = "example-robot-data"
ERD_ROBOTS = "example-robot-data/robots"


def example_robot_data_share(robot: str) -> Path:
    """The ``cmeel.prefix/share`` folder of the installed example-robot-data (its ``package://`` root)."""
    try:
        dist = importlib.metadata.distribution(ERD_DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        raise ModelSourceNotFound(robot, f"the {ERD_DISTRIBUTION!r} package is not installed") from None
    for entry in dist.files or ():
        parts = Path(str(entry)).parts
        if ERD_DISTRIBUTION in parts[1:]:
            i = parts.index(ERD_DISTRIBUTION, 1)
            if parts[i - 1] == "share":
                share = Path(str(dist.locate_file(Path(*parts[:i]))))
                if share.is_dir():
                    return share
    raise ModelSourceNotFound(robot, f"no share/{ERD_DISTRIBUTION} folder in the installed package")


def _urdf_and_package_dirs(config: ArmConfig) -> tuple[Path, tuple[str, ...]]:
    if config.model.source == "local":
        urdf = config.folder / config.model.urdf
        package_dirs: tuple[str, ...] = (str(config.folder),)
    else:
        share = example_robot_data_share(config.name)
        urdf = share / ERD_ROBOTS / config.model.urdf
        package_dirs = (str(share),)
    if not urdf.is_file():
        raise ModelSourceNotFound(config.name, str(urdf))
    return urdf, package_dirs


def _lock_joints(
    config: ArmConfig, model: pin.Model, geoms: list[pin.GeometryModel]
) -> tuple[pin.Model, list[pin.GeometryModel]]:
    if not config.model.lock_joints:
        return model, geoms
    q_ref = pin.neutral(model)
    ids = []
    for k, name in enumerate(config.model.lock_joints):
        if not model.existJointName(name):
            raise RobotConfigError(config.path, "model.lock_joints", f"the URDF has no joint {name!r}")
        jid = model.getJointId(name)
        ids.append(jid)
        if config.model.lock_q:
            q_ref[model.joints[jid].idx_q] = config.model.lock_q[k]
    reduced, reduced_geoms = pin.buildReducedModel(model, geoms, ids, q_ref)
    return reduced, list(reduced_geoms)


def _mount_frame(
    config: ArmConfig, model: pin.Model, geoms: list[pin.GeometryModel], mount: FrameMount, key: str
) -> None:
    """Add frame ``mount.frame`` (FIXED_JOINT) at its configured placement, or move the URDF's frame of
    that name there; geometry and frames attached to the old frame move with it."""
    if not model.existFrame(mount.parent):
        raise RobotConfigError(config.path, f"{key}.parent", f"the model has no frame {mount.parent!r}")
    parent_id = model.getFrameId(mount.parent)
    parent = model.frames[parent_id]
    M_parent_frame = pin.SE3(pin.rpy.rpyToMatrix(np.array(mount.rpy_rad)), np.array(mount.xyz_m))
    M_joint_frame = parent.placement * M_parent_frame
    new = pin.Frame(mount.frame, parent.parentJoint, parent_id, M_joint_frame, pin.FrameType.FIXED_JOINT)
    if not model.existFrame(mount.frame):
        model.addFrame(new, False)
        return
    fid = model.getFrameId(mount.frame)
    old = model.frames[fid]
    if old.parentJoint != parent.parentJoint:
        raise RobotConfigError(
            config.path, f"{key}.parent", f"frame {mount.frame!r} is not on the same body as {mount.parent!r}"
        )
    # The URDF's link frame, and the fixed joint frame at the same place, move to the new placement;
    # geometry and child frames expressed relative to them keep their pose relative to the frame.
    M_move = M_joint_frame * old.placement.inverse()
    moved = {fid}
    joint_frame = model.frames[old.parentFrame]
    if joint_frame.type == pin.FrameType.FIXED_JOINT and joint_frame.placement.isApprox(old.placement):
        moved.add(int(old.parentFrame))
    for i in moved:
        model.frames[i] = pin.Frame(
            model.frames[i].name, parent.parentJoint, parent_id, M_joint_frame, pin.FrameType.FIXED_JOINT
        )
    for i, f in enumerate(model.frames):
        if i not in moved and f.parentFrame in moved:
            model.frames[i] = pin.Frame(f.name, f.parentJoint, f.parentFrame, M_move * f.placement, f.type)
    for geom in geoms:
        for obj in geom.geometryObjects:
            if obj.parentFrame in moved:
                obj.placement = M_move * obj.placement


def _limits(config: ArmConfig, model: pin.Model) -> JointLimits:
    """Configured limits, checked to be no looser than the URDF's; the model's own limits are set to them."""
    nq = model.nq
    names = tuple(model.names[1:])
    lim = config.limits
    arrays = {}
    for key in ("v_max", "a_max", "j_max", "q_min", "q_max"):
        values = getattr(lim, key)
        if values is None:
            continue
        if len(values) != nq:
            raise RobotConfigError(config.path, f"limits.{key}", f"must give {nq} values, one per joint {names}")
        arrays[key] = np.array(values, dtype=float)
    q_min = arrays.get("q_min", model.lowerPositionLimit.copy())
    q_max = arrays.get("q_max", model.upperPositionLimit.copy())
    checks = (
        ("v_max", arrays["v_max"], model.velocityLimit, np.greater),
        ("q_min", q_min, model.lowerPositionLimit, np.less),
        ("q_max", q_max, model.upperPositionLimit, np.greater),
    )
    for key, value, urdf, looser in checks:
        bad = np.flatnonzero(looser(value, urdf))
        if bad.size:
            j = int(bad[0])
            raise LimitLooserThanUrdf(config.path, names[j], key, float(value[j]), float(urdf[j]))
    for key in ("v_max", "a_max", "j_max"):
        bad = np.flatnonzero(~(arrays[key] > 0) | ~np.isfinite(arrays[key]))
        if bad.size:
            j = int(bad[0])
            raise RobotConfigError(config.path, f"limits.{key}", f"joint {names[j]!r}: must be finite and > 0")
    if np.any(q_min >= q_max):
        j = int(np.flatnonzero(q_min >= q_max)[0])
        raise RobotConfigError(config.path, "limits", f"joint {names[j]!r}: q_min must be below q_max")
    model.lowerPositionLimit = q_min
    model.upperPositionLimit = q_max
    model.velocityLimit = arrays["v_max"]
    return JointLimits(q_min=q_min, q_max=q_max, v_max=arrays["v_max"], a_max=arrays["a_max"], j_max=arrays["j_max"])


def _reach(config: ArmConfig, robot: Robot) -> Reach:
    """The wrist-centre reach sphere, checking that the wrist frame is fixed relative to the tool frame."""
    cfg: ReachConfig = config.reach
    model, tool_frame = robot.model, robot.tool_frame
    if not model.existFrame(cfg.wrist_frame):
        raise RobotConfigError(config.path, "reach.wrist_frame", f"the model has no frame {cfg.wrist_frame!r}")
    wrist = model.frames[model.getFrameId(cfg.wrist_frame)]
    kin = Kinematics(robot)
    p_tool_wrist = []
    rng = np.random.default_rng(0)
    for _ in range(2):
        q = rng.uniform(robot.limits.q_min, robot.limits.q_max)
        T_tool_base = kin.placement(q, tool_frame).inverse()
        p_tool_wrist.append(T_tool_base.act(kin.placement(q, cfg.wrist_frame).translation))
    if not np.allclose(p_tool_wrist[0], p_tool_wrist[1], atol=1e-9):
        raise RobotConfigError(
            config.path, "reach.wrist_frame", f"frame {cfg.wrist_frame!r} moves relative to {tool_frame!r}"
        )
    if cfg.center_xyz_m is not None:
        center = np.array(cfg.center_xyz_m)
    else:
        center = model.jointPlacements[1].translation.copy()
    if cfg.radius_m is not None:
        radius = float(cfg.radius_m)
    else:
        # Triangle inequality along the chain: joint 1's origin, each later joint's origin, the wrist frame.
        chain = []
        j = wrist.parentJoint
        while j > 1:
            chain.append(float(np.linalg.norm(model.jointPlacements[j].translation)))
            j = model.parents[j]
        radius = float(np.linalg.norm(center - model.jointPlacements[1].translation)) + sum(chain)
        radius += float(np.linalg.norm(wrist.placement.translation))
    return Reach(wrist_frame=cfg.wrist_frame, center_m=center, radius_m=radius)


def _checked_pairs(config: ArmConfig, model: pin.Model) -> tuple[tuple[str, str], ...]:
    """The configured never-checked link pairs, each link checked to exist."""
    for pair in config.disabled_collision_pairs:
        for link in pair:
            if not model.existFrame(link):
                raise RobotConfigError(config.path, "collision.disabled_pairs", f"the model has no link {link!r}")
    return config.disabled_collision_pairs


def _assembled(
    config: ArmConfig, urdf: Path, package_dirs: tuple[str, ...], visual: bool
) -> tuple[pin.Model, pin.GeometryModel, pin.GeometryModel | None]:
    """The kinematic model and its collision geometry (with ``visual``, the visual geometry too) from the
    URDF: joints locked, the lidar and TCP frames mounted, the tool bodies added. The same steps in the
    same order every time, so a visual model built later has the frame and joint ids of the first model."""
    kinds = [pin.GeometryType.COLLISION] + ([pin.GeometryType.VISUAL] if visual else [])
    model, *geoms = pin.buildModelsFromUrdf(str(urdf), package_dirs=list(package_dirs), geometry_types=kinds)
    model, geoms = _lock_joints(config, model, geoms)
    if not model.existFrame(config.model.tool_frame):
        raise RobotConfigError(config.path, "model.tool_frame", f"the model has no frame {config.model.tool_frame!r}")
    _mount_frame(config, model, geoms, config.lidar, "mount.lidar")
    _mount_frame(config, model, geoms, config.tcp, "gripper")
    add_tool_bodies(config, model, geoms[0], geoms[1] if visual else None)
    return model, geoms[0], geoms[1] if visual else None


@dataclass(frozen=True)
class VisualBuilder:
    """Builds the visual geometry when the robot's ``visual_model`` is first read (the preview, the URDF
    export): a plan never draws it, and an example-robot-data arm's meshes are most of its loading time.
    Plain values only, so a ``Robot`` still pickles."""

    config: ArmConfig
    urdf: Path
    package_dirs: tuple[str, ...]

    def __call__(self) -> pin.GeometryModel:
        visual = _assembled(self.config, self.urdf, self.package_dirs, visual=True)[2]
        assert visual is not None
        return visual


def build_robot(config: ArmConfig) -> Robot:
    """The ``Robot`` described by ``config`` (see ``robots.config``); its visual geometry is built on first
    use (``Robot.visual_model``)."""
    urdf, package_dirs = _urdf_and_package_dirs(config)
    model, collision, _ = _assembled(config, urdf, package_dirs, visual=False)
    limits = _limits(config, model)
    q_observe = np.array(config.q_observe, dtype=float)
    if q_observe.shape != (model.nq,) or not np.all(np.isfinite(q_observe)):
        raise RobotConfigError(config.path, "observe.q", f"must give {model.nq} finite joint angles [rad]")
    outside = outside_limits(limits, q_observe)
    if outside is not None:
        joint = model.names[outside.joint + 1]
        raise RobotConfigError(
            config.path, "observe.q", f"joint {joint!r} = {outside.q_rad:g} rad is outside its limits"
        )
    robot = Robot(
        name=config.name,
        model=model,
        collision_model=collision,
        visual_source=VisualBuilder(config, urdf, package_dirs),
        limits=limits,
        tool_frame=config.model.tool_frame,
        lidar_frame=config.lidar.frame,
        tcp_frame=config.tcp.frame,
        q_observe=q_observe,
        urdf_path=urdf,
        package_dirs=package_dirs,
        observe_cell=config.observe_cell,
        disabled_collision_pairs=_checked_pairs(config, model),
    )
    return replace(robot, reach=_reach(config, robot))
