"""The mooring pipeline, read top to bottom as the data flows:

    scan --perceive--> Detection (lidar frame) --to_base--> bollard in the base frame --plan--> Plan

Each stage is a call into its package (``perception``, ``robots``, ``planning``); this class only holds
what they need (config, templates, robot, cell) and converts between their types.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from mooring.arms import arm_planning, load_arm
from mooring.config import MooringConfig, load_config
from perception.model import BollardModel
from perception.pipeline import BollardPerception
from perception.scan import Scan
from perception.types import Detection
from planning.errors import PlanningError
from planning.planner import plan_placement
from planning.task import BollardGeometry, PlacementTask, RopeLineObstacle, TaskOccupants
from planning.types import Plan
from robots.cell import Cell
from robots.errors import IkError
from robots.kinematics import T_base_lidar
from robots.robot import Robot


@dataclass(frozen=True)
class BaseTarget:
    """The bollard in the robot's base frame at the scan's joint angles ``q`` [rad]."""

    p_base: np.ndarray  # (3,) the detection's top-surface centroid [m]
    p_base_axis_top: np.ndarray  # (3,) the head's highest point on its axis, where planning aims [m]
    up_base: np.ndarray  # (3,) bollard axis (unit)
    T_base_lidar: np.ndarray  # (4, 4) the scan's pose


@dataclass
class MooringResult:
    """Everything one run produced; ``plan_error`` is the refusal when no plan was made."""

    scene: str
    method: str
    q_scan: np.ndarray
    detection: Detection
    target: BaseTarget | None = None
    plan: Plan | None = None
    plan_error: PlanningError | IkError | None = None  # IK's refusals come from robots
    timing_ms: dict[str, float] = field(default_factory=dict)


def bollard_geometry(model: BollardModel) -> BollardGeometry:
    """Planning's view of the bollard, measured on the scaled CAD model: the head top's highest point
    above the base, the head's radius about the axis, and its depth from that highest point down to its
    underside."""
    return BollardGeometry(head_radius_m=model.head_radius_m, head_depth_m=model.head_depth_m, height_m=model.height_m)


def axis_top_bollard(model: BollardModel) -> np.ndarray:
    """The point planning aims at, in the bollard frame: on the axis (through the top's centroid), at the
    head's highest point [m]."""
    return np.array([model.top_centroid[0], model.height_m, model.top_centroid[2]])


def task_occupants(detection: Detection, T_base_lidar: np.ndarray, reach_m: float) -> TaskOccupants:
    """Planning's view of the rope already on a found bollard: the highest eye's top above the bollard's
    foot [m] within ``reach_m`` [m] of the axis (where the new eye drops: its radius plus the padding) and
    the lines leading away in the base frame [m] (from ``detection.occupants``, bollard frame)."""
    occ = detection.occupants
    if occ is None or occ.T_lidar_bollard is None or not occ.occupied:
        return TaskOccupants()
    T = np.asarray(T_base_lidar) @ occ.T_lidar_bollard  # T_base_bollard
    R, t = T[:3, :3], T[:3, 3]
    lines = []
    for line in occ.lines:
        d = R @ line.direction_b
        lines.append(
            RopeLineObstacle(
                p_base_from=R @ line.p_from_b + t,
                p_base_to=R @ line.p_to_b + t,
                rise_rad=float(np.arcsin(np.clip(d[2], -1.0, 1.0))),
            )
        )
    return TaskOccupants(eye_top_m=occ.highest_eye_within_m(reach_m), lines=tuple(lines))


class MooringPipeline:
    """Perception, kinematics and planning wired together for one arm in one cell."""

    def __init__(self, config: MooringConfig, perception: BollardPerception, robot: Robot, cell: Cell) -> None:
        self.config = config
        self.perception = perception
        self.robot = robot
        self.cell = cell
        self.geometry = bollard_geometry(perception.model)

    @staticmethod
    def from_config(
        path: str | Path | None = None, seed: int | None = None, robot: str | None = None, cell: str | None = None
    ) -> MooringPipeline:
        """The pipeline of the site configuration ``path`` (default ``config/mooring.toml``); ``seed``
        overrides perception's random seed; ``robot`` and ``cell`` choose another arm and cell than the
        site's (``--robot``/``--cell``): that arm then comes with its own defaults (its cell, observation pose
        and ``robots/<arm>/planning.toml``)."""
        config = load_config(path)
        site_file = config.source  # (replace() does not carry it: not an init field)
        if seed is not None:
            config = replace(config, perception=config.perception.with_seed(seed))
        app = config.app
        template = app.path(app.calibration_template) if app.calibration_template else None
        perception = BollardPerception.from_config(config.perception, calibration=template)
        cell_name: str | None = cell
        if robot is None or robot == app.robot:
            arm, arm_config = app.robot, app.path(app.robot_config) if app.robot_config else None
            cell_name = cell or app.cell
        else:  # another arm than the site's: its own config.toml and cell, unless --cell says otherwise
            arm, arm_config = robot, None
        loaded_robot, loaded_cell = load_arm(arm, cell_name, arm_config)
        planning = arm_planning(arm, site_file)
        if planning is not None:
            config = replace(config, planning=planning)
        object.__setattr__(config, "source", site_file)  # frozen, and not an init field
        return MooringPipeline(config, perception, loaded_robot, loaded_cell)

    @property
    def occupant_reach_m(self) -> float:
        """How far from the axis [m] an existing eye is under the new one: its radius plus the padding."""
        planning = self.config.planning
        return planning.eye_radius_m + planning.collision_padding_m

    def perceive(self, scan: Scan, method: str) -> Detection:
        return self.perception.detect(scan, method)

    def to_base(self, detection: Detection, q_scan: np.ndarray) -> BaseTarget:
        """Map a found detection through the arm's kinematics at the scan's joint angles."""
        T = T_base_lidar(self.robot, q_scan)
        p = T[:3, :3] @ detection.p_lidar + T[:3, 3]
        up = T[:3, :3] @ detection.normal_lidar
        T_base_bollard = T @ detection.T_lidar_template
        p_top = T_base_bollard[:3, :3] @ axis_top_bollard(self.perception.model) + T_base_bollard[:3, 3]
        return BaseTarget(p_base=p, p_base_axis_top=p_top, up_base=up / np.linalg.norm(up), T_base_lidar=T)

    def plan(self, detection: Detection, target: BaseTarget, q_start: np.ndarray) -> Plan:
        task = PlacementTask(
            p_base_top=target.p_base_axis_top,
            up_base=target.up_base,
            bollard=self.geometry,
            sigma_m=float(detection.sigma_m),
            occupants=task_occupants(detection, target.T_base_lidar, self.occupant_reach_m),
        )
        return plan_placement(task, self.robot, q_start, self.cell, self.config.planning, self.config.ik)

    def run(self, scan: Scan, q_scan: np.ndarray | None = None, method: str | None = None) -> MooringResult:
        """The whole flow for one scan; a refusal at any stage is recorded in the result, not raised."""
        method = method or self.config.app.method
        q = self.robot.q_observe.copy() if q_scan is None else np.asarray(q_scan, float)
        t0 = time.perf_counter()
        det = self.perceive(scan, method)
        t1 = time.perf_counter()
        result = MooringResult(
            scene=scan.source, method=method, q_scan=q, detection=det, timing_ms={"perceive": 1e3 * (t1 - t0)}
        )
        if not det.found:
            return result
        result.target = self.to_base(det, q)
        try:
            result.plan = self.plan(det, result.target, q)
        except (PlanningError, IkError) as exc:
            result.plan_error = exc
        result.timing_ms["plan"] = 1e3 * (time.perf_counter() - t1)
        return result
