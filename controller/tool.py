"""The gripper's tool frame as the controller sees it: the TCP in the flange frame (ABB's ``tool0``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from controller.rapid import ToolFrame


def tool_frame(robot: Any) -> ToolFrame:
    """The TCP (``robot.tcp_frame``) in the flange frame ``robot.tool_frame`` at the observe pose, position
    [m] rounded to 1 nm, quaternion with w >= 0 (one of its two signs, so the module text is reproducible)."""
    import pinocchio as pin

    from robots.kinematics import Kinematics

    kin = Kinematics(robot)
    T_tool0_tcp = kin.placement(robot.q_observe, robot.tool_frame).inverse() * kin.placement(
        robot.q_observe, robot.tcp_frame
    )
    x, y, z, w = (float(v) for v in pin.Quaternion(T_tool0_tcp.rotation).coeffs())
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    xyz = tuple(float(v) for v in np.round(T_tool0_tcp.translation, 9))
    return ToolFrame(xyz_m=(xyz[0], xyz[1], xyz[2]), quat_wxyz=(w, x, y, z))
