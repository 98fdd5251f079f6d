"""``python -m robots.export --robot NAME --out DIR``: the arm as ROS 2 / MoveIt reads it.

Writes, from the same loaded ``Robot`` the planner uses:

- ``DIR/<name>.urdf``: the arm's URDF with the mounted frames of its ``config.toml`` (``lidar`` and the rope
  TCP ``rope_tcp``) as fixed joints on the tool frame, so RViz and MoveIt show the tool the planner uses,
  and, where the arm's own URDF has none, the gripper bar and lidar body the loader adds (``gripper`` link);
- ``DIR/<name>.srdf``: group ``manipulator`` (the chain from the root link to the rope TCP), its group
  state ``observe`` (the observation pose), and ``disable_collisions`` for every link pair the planner does
  not check (``Adjacent``: links on the same or neighbouring joints; ``User``: the config's disabled pairs);
- ``DIR/joint_limits.yaml``: MoveIt's joint limits (position, velocity [rad/s], acceleration [rad/s^2],
  jerk [rad/s^3]) of the configured limits, which are never looser than the URDF's.

``--sync-urdf`` rewrites a local arm's own URDF (``robots/<name>/*.urdf``) so that its tool frames are the
config's (run it after editing ``[mount.lidar]`` or ``[gripper]``; a test checks they agree).
"""

from __future__ import annotations

import argparse
import re
import sys
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import yaml

from clikit.outputs import check_folder
from robots.robot import Robot
from robots.tool_bodies import GRIPPER_LINK

GROUP = "manipulator"
OBSERVE_STATE = "observe"


def _fmt(values: np.ndarray) -> str:
    return " ".join(f"{float(v):.14g}" if abs(v) > 1e-12 else "0" for v in values)  # FK rounding off


def mounted_frames(robot: Robot) -> dict[str, pin.SE3]:
    """The lidar and rope-TCP placements relative to the tool frame (``M_tool_frame``, [m])."""
    model = robot.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    oM_tool = data.oMf[robot.frame_id(robot.tool_frame)]
    return {f: oM_tool.actInv(data.oMf[robot.frame_id(f)]) for f in (robot.lidar_frame, robot.tcp_frame)}


def _parse(path: Path) -> ET.Element:
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    root = ET.parse(path, parser).getroot()
    if root is None or root.tag != "robot":
        raise ValueError(f"{path} is not a URDF (no <robot> root element)")
    return root


def _child(joint: ET.Element) -> str:
    child = joint.find("child")
    if child is None or child.get("link") is None:
        raise ValueError(f"URDF joint {joint.get('name')!r} has no child link")
    return str(child.get("link"))


def _urdf_geometry(obj: pin.GeometryObject) -> ET.Element:
    """A ``<geometry>`` for a coal box or cylinder (the shapes of ``robots.tool_bodies``)."""
    geometry = ET.Element("geometry")
    shape = obj.geometry
    if isinstance(shape, coal.Box):
        ET.SubElement(geometry, "box", size=_fmt(2.0 * np.asarray(shape.halfSide)))
    elif isinstance(shape, coal.Cylinder):
        ET.SubElement(geometry, "cylinder", radius=f"{shape.radius:.14g}", length=f"{2.0 * shape.halfLength:.14g}")
    else:
        raise ValueError(f"geometry {obj.name!r}: no URDF shape for {type(shape).__name__}")
    return geometry


def _add_tool_bodies(robot: Robot, root: ET.Element) -> None:
    """Give the ``gripper`` and lidar links the geometry the loader added (arms whose URDF lacks them):
    each tag ``<visual>`` and ``<collision>`` with the shape at its placement in the link's frame."""
    links = {str(link.get("name")): link for link in root.findall("link")}
    model = robot.model
    if GRIPPER_LINK not in links:
        links[GRIPPER_LINK] = ET.SubElement(root, "link", name=GRIPPER_LINK)
        joint = ET.SubElement(root, "joint", name=f"{robot.tool_frame}-{GRIPPER_LINK}", type="fixed")
        M_tool_gripper = model.frames[robot.frame_id(robot.tool_frame)].placement.actInv(
            model.frames[robot.frame_id(GRIPPER_LINK)].placement
        )
        ET.SubElement(joint, "parent", link=robot.tool_frame)
        ET.SubElement(joint, "child", link=GRIPPER_LINK)
        ET.SubElement(
            joint,
            "origin",
            xyz=_fmt(M_tool_gripper.translation),
            rpy=_fmt(pin.rpy.matrixToRpy(M_tool_gripper.rotation)),
        )
    for frame in (GRIPPER_LINK, robot.lidar_frame):
        link = links[frame]
        if link.find("collision") is not None:
            continue
        for tag, geom in (("visual", robot.visual_model), ("collision", robot.collision_model)):
            for obj in geom.geometryObjects:
                if model.frames[int(obj.parentFrame)].name != frame:
                    continue
                M_link_obj = model.frames[int(obj.parentFrame)].placement.actInv(obj.placement)
                element = ET.SubElement(link, tag)
                ET.SubElement(
                    element,
                    "origin",
                    xyz=_fmt(M_link_obj.translation),
                    rpy=_fmt(pin.rpy.matrixToRpy(M_link_obj.rotation)),
                )
                element.append(_urdf_geometry(obj))


def urdf_with_mounts(robot: Robot) -> ET.Element:
    """The arm's URDF (from ``robot.urdf_path``) with its lidar and rope-TCP frames placed as the
    configuration says: an existing fixed joint whose child is that frame is re-parented to the tool frame
    and moved; otherwise a link and a fixed joint ``<tool>-<frame>`` are added."""
    root = _parse(robot.urdf_path)
    links = {link.get("name") for link in root.findall("link")}
    joint_of_child = {_child(j): j for j in root.findall("joint")}
    for frame, M in mounted_frames(robot).items():
        joint = joint_of_child.get(frame)
        if joint is None:
            if frame not in links:
                root.append(ET.Element("link", name=frame))
            joint = ET.SubElement(root, "joint", name=f"{robot.tool_frame}-{frame}", type="fixed")
            ET.SubElement(joint, "parent", link=robot.tool_frame)
            ET.SubElement(joint, "child", link=frame)
            ET.SubElement(joint, "origin")
        if joint.get("type") != "fixed":
            raise ValueError(f"robot {robot.name!r}: the URDF moves frame {frame!r} by a {joint.get('type')} joint")
        joint.find("parent").set("link", robot.tool_frame)  # type: ignore[union-attr]
        origin = joint.find("origin")
        if origin is None:
            origin = ET.SubElement(joint, "origin")
        origin.set("xyz", _fmt(M.translation))
        origin.set("rpy", _fmt(pin.rpy.matrixToRpy(M.rotation)))
    _add_tool_bodies(robot, root)
    ET.indent(root)
    return root


def sync_urdf_text(text: str, robot: Robot) -> str:
    """``text`` (a URDF) with the ``<parent>`` and ``<origin>`` of the fixed joints that carry the lidar and
    rope-TCP frames set from the configuration; the rest of the file (comments, layout) is kept as it is."""
    for frame, M in mounted_frames(robot).items():
        block = re.compile(
            r'<joint\b(?:(?!</joint>).)*?<child\s+link="' + re.escape(frame) + r'"\s*/>(?:(?!</joint>).)*?</joint>',
            re.DOTALL,
        )
        found = block.findall(text)
        if len(found) != 1:
            raise ValueError(f"robot {robot.name!r}: the URDF has {len(found)} joints with child {frame!r}, not one")
        origin = f'<origin xyz="{_fmt(M.translation)}" rpy="{_fmt(pin.rpy.matrixToRpy(M.rotation))}"/>'
        new = re.sub(r"<origin\b[^>]*/>", origin, found[0], count=1)
        new = re.sub(r'<parent\s+link="[^"]*"\s*/>', f'<parent link="{robot.tool_frame}"/>', new, count=1)
        text = text.replace(found[0], new)
    return text


def root_link(urdf: ET.Element) -> str:
    """The URDF's root link: the one link that is no joint's child."""
    children = {_child(j) for j in urdf.findall("joint")}
    roots = [str(link.get("name")) for link in urdf.findall("link") if link.get("name") not in children]
    if len(roots) != 1:
        raise ValueError(f"the URDF has {len(roots)} root links {roots}, not one")
    return roots[0]


def _adjacent(model: pin.Model, a: int, b: int) -> bool:
    return a == b or int(model.parents[a]) == b or int(model.parents[b]) == a


def unchecked_link_pairs(robot: Robot) -> dict[tuple[str, str], str]:
    """Link pairs (sorted names) the planner never checks for self-collision, with MoveIt's reason:
    ``Adjacent`` (both fixed to the base, or on the same or neighbouring joints) or ``User`` (configured)."""
    model = robot.model
    joint_of: dict[str, int] = {}
    for obj in robot.collision_model.geometryObjects:
        joint_of[model.frames[int(obj.parentFrame)].name] = int(obj.parentJoint)
    configured = {tuple(sorted(p)) for p in robot.disabled_collision_pairs}
    names = sorted(joint_of)
    pairs: dict[tuple[str, str], str] = {}
    for n, a in enumerate(names):
        for b in names[n + 1 :]:
            ja, jb = joint_of[a], joint_of[b]
            if (ja == 0 and jb == 0) or _adjacent(model, ja, jb):
                pairs[(a, b)] = "Adjacent"
            elif (a, b) in configured:
                pairs[(a, b)] = "User"
    return pairs


def srdf(robot: Robot, urdf: ET.Element) -> ET.Element:
    """The arm's SRDF: group, observation state, disabled collision pairs (see the module docstring)."""
    root = ET.Element("robot", name=str(urdf.get("name")))
    group = ET.SubElement(root, "group", name=GROUP)
    ET.SubElement(group, "chain", base_link=root_link(urdf), tip_link=robot.tcp_frame)
    state = ET.SubElement(root, "group_state", name=OBSERVE_STATE, group=GROUP)
    for name, value in zip(robot.joint_names, robot.q_observe):
        ET.SubElement(state, "joint", name=name, value=f"{float(value):.17g}")
    for (a, b), reason in unchecked_link_pairs(robot).items():
        ET.SubElement(root, "disable_collisions", link1=a, link2=b, reason=reason)
    ET.indent(root)
    return root


def joint_limits(robot: Robot) -> dict:
    """MoveIt's ``joint_limits.yaml`` content for the arm's joints (the configured limits)."""
    lim = robot.limits
    joints = {}
    for j, name in enumerate(robot.joint_names):
        joints[name] = {
            "has_position_limits": True,
            "min_position": float(lim.q_min[j]),
            "max_position": float(lim.q_max[j]),
            "has_velocity_limits": True,
            "max_velocity": float(lim.v_max[j]),
            "has_acceleration_limits": True,
            "max_acceleration": float(lim.a_max[j]),
            "has_jerk_limits": True,
            "max_jerk": float(lim.j_max[j]),
        }
    return {"default_velocity_scaling_factor": 1.0, "default_acceleration_scaling_factor": 1.0, "joint_limits": joints}


def _write_xml(root: ET.Element, path: Path) -> Path:
    ET.ElementTree(root).write(path, encoding="unicode", xml_declaration=True)
    with path.open("a") as fh:
        fh.write("\n")
    return path


def export(robot: Robot, out: Path) -> dict[str, Path]:
    """Write ``<name>.urdf``, ``<name>.srdf`` and ``joint_limits.yaml`` into ``out``; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    urdf = urdf_with_mounts(robot)
    header = (
        f"# MoveIt joint limits of {robot.name}, written by python -m robots.export from robots/{robot.name}/"
        "config.toml [limits] (stricter than the URDF's). Units: rad, rad/s, rad/s^2, rad/s^3.\n"
    )
    limits_path = out / "joint_limits.yaml"
    limits_path.write_text(header + yaml.safe_dump(joint_limits(robot), sort_keys=False))
    return {
        "urdf": _write_xml(urdf, out / f"{robot.name}.urdf"),
        "srdf": _write_xml(srdf(robot, urdf), out / f"{robot.name}.srdf"),
        "joint_limits": limits_path,
    }


def main(argv: Sequence[str] | None = None) -> int:
    import robots
    from robots.errors import RobotError

    ap = argparse.ArgumentParser(prog="python -m robots.export", description=__doc__.split("\n\n")[0].split(": ")[1])
    ap.add_argument("--robot", default="abb_irb4600", help=f"one of {', '.join(robots.known_robots())}")
    ap.add_argument("--config", type=Path, help="another config.toml for the arm (another mount)")
    ap.add_argument("--out", type=Path, help="folder for <name>.urdf, <name>.srdf and joint_limits.yaml")
    ap.add_argument("--sync-urdf", action="store_true", help="rewrite a local arm's own URDF with its tool frames")
    args = ap.parse_args(argv)
    if args.out is None and not args.sync_urdf:
        ap.error("give --out DIR and/or --sync-urdf")
    try:
        if args.out is not None:
            check_folder("--out", args.out)
        robot = robots.load(args.robot, args.config)
        if args.sync_urdf:
            if robots.ROBOTS_DIR not in robot.urdf_path.parents:
                raise ValueError(f"robot {robot.name!r} has no URDF of its own in robots/ (it comes from a package)")
            robot.urdf_path.write_text(sync_urdf_text(robot.urdf_path.read_text(), robot))
            print(f"updated {robot.urdf_path}")
        if args.out is not None:
            for kind, path in export(robot, args.out).items():
                print(f"{kind:13s} {path}")
    except (RobotError, ValueError, OSError) as exc:
        print(f"error: {str(exc).rstrip('.')}.", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
