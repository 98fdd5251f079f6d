"""Planning's error hierarchy: every refusal is a ``PlanningError`` that carries its context.

Each exception keeps the facts a caller needs (which joint, which limit, which frame, the numbers) as
attributes, and its message is one sentence built from them.
"""

from __future__ import annotations


class PlanningError(Exception):
    """Base class of every refusal raised while planning a motion."""


class StartOutOfLimits(PlanningError):
    """The start configuration lies outside a joint's position limits."""

    def __init__(self, joint: str, q_rad: float, q_min_rad: float, q_max_rad: float) -> None:
        self.joint = joint
        self.q_rad = q_rad
        self.q_min_rad = q_min_rad
        self.q_max_rad = q_max_rad
        super().__init__(
            f"start position of joint {joint!r} is {q_rad:.4f} rad, outside its limits "
            f"[{q_min_rad:.4f}, {q_max_rad:.4f}] rad."
        )


class BollardInKeepOut(PlanningError):
    """The bollard is not where the cell allows one: off the quay, or too close to the robot's base."""

    def __init__(self, region: str, p_base: tuple[float, float, float], detail: str) -> None:
        self.region = region
        self.p_base = p_base
        self.detail = detail
        x, y, z = p_base
        super().__init__(
            f"bollard top at ({x:.3f}, {y:.3f}, {z:.3f}) m in the base frame violates the {region}: {detail}."
        )


class InsufficientMargin(PlanningError):
    """The rope's eye does not clear the bollard's head by the required margin."""

    def __init__(self, margin_m: float, required_m: float, where: str = "eye vs head") -> None:
        self.margin_m = margin_m
        self.required_m = required_m
        self.where = where
        super().__init__(f"{where} margin is {margin_m * 1e3:.1f} mm but {required_m * 1e3:.1f} mm is required.")


class LimitViolation(PlanningError):
    """A sampled trajectory exceeds a joint limit (position, velocity, acceleration or jerk)."""

    def __init__(self, joint: str, quantity: str, t_s: float, value: float, limit: float, unit: str) -> None:
        self.joint = joint
        self.quantity = quantity
        self.t_s = t_s
        self.value = value
        self.limit = limit
        self.unit = unit
        super().__init__(
            f"joint {joint!r} {quantity} is {value:.4g} {unit} at t = {t_s:.3f} s, beyond its limit {limit:.4g} {unit}."
        )


class CollisionDetected(PlanningError):
    """A link of the arm comes closer to an obstacle (or another link) than the collision padding."""

    def __init__(self, link: str, obstacle: str, t_s: float, distance_m: float, padding_m: float) -> None:
        self.link = link
        self.obstacle = obstacle
        self.t_s = t_s
        self.distance_m = distance_m
        self.padding_m = padding_m
        super().__init__(
            f"link {link!r} is {distance_m * 1e3:.1f} mm from {obstacle!r} at t = {t_s:.3f} s, "
            f"inside the {padding_m * 1e3:.1f} mm padding."
        )


class LineDeviation(PlanningError):
    """The TCP leaves the straight Cartesian line it must follow by more than the tolerance."""

    def __init__(self, phase: str, frame: str, t_s: float, deviation_m: float, tolerance_m: float) -> None:
        self.phase = phase
        self.frame = frame
        self.t_s = t_s
        self.deviation_m = deviation_m
        self.tolerance_m = tolerance_m
        super().__init__(
            f"frame {frame!r} deviates {deviation_m * 1e3:.2f} mm from the {phase} line at t = {t_s:.3f} s, "
            f"more than the {tolerance_m * 1e3:.2f} mm tolerance."
        )


class LineTrackingFailed(PlanningError):
    """The warm-started IK along a straight Cartesian line did not converge at some path sample."""

    def __init__(self, phase: str, frame: str, s_m: float, residual: float, iterations: int) -> None:
        self.phase = phase
        self.frame = frame
        self.s_m = s_m
        self.residual = residual
        self.iterations = iterations
        super().__init__(
            f"IK of frame {frame!r} on the {phase} line did not converge at s = {s_m:.4f} m "
            f"(residual {residual:.3g} after {iterations} iterations)."
        )


class TrajectoryGenerationFailed(PlanningError):
    """Ruckig refused a segment (invalid input or no profile within the limits)."""

    def __init__(self, segment: str, detail: str) -> None:
        self.segment = segment
        self.detail = detail
        super().__init__(f"Ruckig could not time segment {segment!r}: {detail}.")


class PiecesDoNotJoin(PlanningError):
    """Two consecutive pieces do not meet in the same joint state (a planner bug, never silently bridged)."""

    def __init__(self, before: str, after: str, gap_rad: float) -> None:
        self.before = before
        self.after = after
        self.gap_rad = gap_rad
        super().__init__(f"piece {after!r} starts {gap_rad:.3g} rad away from where {before!r} ends.")


class OccupiedBollard(PlanningError):
    """Rope already on the bollard leaves no safe placement: the release would be above the head, or every
    approach side meets a line leading away. ``detail`` says which, with the numbers."""

    def __init__(self, detail: str) -> None:
        self.detail = detail
        super().__init__(f"the bollard is occupied: {detail}.")


class OccupantTooClose(PlanningError):
    """The rope's eye on the sampled trajectory comes closer to rope already on the bollard than allowed."""

    def __init__(self, occupant: str, t_s: float, distance_m: float, padding_m: float) -> None:
        self.occupant = occupant
        self.t_s = t_s
        self.distance_m = distance_m
        self.padding_m = padding_m
        super().__init__(
            f"the eye comes {distance_m * 1e3:.1f} mm from {occupant} at t = {t_s:.3f} s "
            f"(at least {padding_m * 1e3:.1f} mm required)."
        )
