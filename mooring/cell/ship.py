"""The ship's motion at the quay: the robot base's pose relative to the quay over time (the truth).

Frames: ``quay`` is fixed to the quay and coincides with the robot's ``base`` frame when the ship is at
its mean position (so the cell's nominal bollard, given in the base frame, is where the bollard stands in
the quay frame). ``T_quay_base(t)`` = translation (surge along the ship's long axis, sway across it,
heave up) times rotation (yaw about up, roll about the long axis, pitch about the transverse axis, all
about the base origin). The ship's long axis is the quay edge's direction.

Each degree of freedom is a narrow band of three sinusoids (periods 0.85, 1 and 1.2 times the sea
state's, weights 0.25/0.5/0.25, seeded random phases), so its peak never exceeds the tabled amplitude.
A motion file gives the six values tabulated in time instead (CSV: ``t_s, surge_m, sway_m, heave_m,
roll_rad, pitch_rad, yaw_rad``, linearly interpolated, held constant outside its span).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from mooring.cell.config import SeaState
from mooring.cell.errors import MotionFileError

DOFS = ("surge", "sway", "heave", "roll", "pitch", "yaw")
_PERIOD_FACTORS = np.array([0.85, 1.0, 1.2])
_WEIGHTS = np.array([0.25, 0.5, 0.25])


class ShipMotion(Protocol):
    """Anything that gives the six motion values (n, 6) at times ``t_s`` (n,) [s]: surge, sway, heave
    [m], roll, pitch, yaw [rad]."""

    def dofs(self, t_s: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class WaveMotion:
    """Sum of sinusoids: ``amplitude`` (6, k) [m | rad], ``omega`` (6, k) [rad/s], ``phase`` (6, k) [rad]."""

    amplitude: np.ndarray
    omega: np.ndarray
    phase: np.ndarray

    @staticmethod
    def from_sea_state(sea: SeaState, seed: int) -> WaveMotion:
        """The sea state's six DoFs as narrow-band motions with random phases from ``seed``."""
        rng = np.random.default_rng(seed)
        amp = np.array([getattr(sea, d).amplitude for d in DOFS])[:, None] * _WEIGHTS[None, :]
        period = np.array([getattr(sea, d).period_s for d in DOFS])[:, None] * _PERIOD_FACTORS[None, :]
        return WaveMotion(amp, 2.0 * np.pi / period, rng.uniform(0.0, 2.0 * np.pi, amp.shape))

    def dofs(self, t_s: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        arg = t[:, None, None] * self.omega[None] + self.phase[None]
        return (self.amplitude[None] * np.sin(arg)).sum(axis=2)


@dataclass(frozen=True)
class TabulatedMotion:
    """Motion read from a file: ``t_s`` (n,) increasing [s], ``values`` (n, 6)."""

    t_s: np.ndarray
    values: np.ndarray

    @staticmethod
    def from_csv(path: str | Path) -> TabulatedMotion:
        """Read ``t_s, surge_m, sway_m, heave_m, roll_rad, pitch_rad, yaw_rad`` (header row required)."""
        path = Path(path)
        expected = ["t_s", "surge_m", "sway_m", "heave_m", "roll_rad", "pitch_rad", "yaw_rad"]
        try:
            with path.open(newline="") as fh:
                rows = list(csv.reader(fh))
        except OSError as exc:
            raise MotionFileError(str(path), f"cannot be read ({exc.strerror})") from exc
        if not rows or [c.strip() for c in rows[0]] != expected:
            raise MotionFileError(str(path), f"the header must be {','.join(expected)}")
        try:
            table = np.array([[float(v) for v in row] for row in rows[1:] if row], dtype=float)
        except ValueError as exc:
            raise MotionFileError(str(path), f"holds a value that is not a number ({exc})") from exc
        if table.ndim != 2 or table.shape[0] < 2 or table.shape[1] != 7:
            raise MotionFileError(str(path), "needs at least two rows of seven numbers")
        if not np.isfinite(table).all():
            raise MotionFileError(str(path), "holds NaN or infinite values")
        if np.any(np.diff(table[:, 0]) <= 0.0):
            raise MotionFileError(str(path), "its times t_s must increase strictly")
        return TabulatedMotion(table[:, 0], table[:, 1:])

    def dofs(self, t_s: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        return np.stack([np.interp(t, self.t_s, self.values[:, k]) for k in range(6)], axis=1)


def _rot(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotations (n, 3, 3) by ``angle`` (n,) [rad] about the unit ``axis`` (3,)."""
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


@dataclass(frozen=True)
class Ship:
    """The base frame's motion relative to the quay, and what follows from it for points fixed on the quay.

    ``long_axis_xy``: the ship's long axis in the base frame's x-y plane (the quay edge's direction).
    """

    motion: ShipMotion
    long_axis_xy: tuple[float, float] = (0.0, 1.0)

    def _axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a = np.array([*self.long_axis_xy, 0.0], dtype=float)
        a /= np.linalg.norm(a)
        up = np.array([0.0, 0.0, 1.0])
        return a, np.cross(up, a), up  # long, transverse (across, 90 deg left of the long axis), up

    def T_quay_base(self, t_s: np.ndarray | float) -> np.ndarray:
        """(n, 4, 4) poses of the base frame in the quay frame at times ``t_s`` [s]."""
        d = self.motion.dofs(np.atleast_1d(np.asarray(t_s, dtype=float)))
        long, across, up = self._axes()
        R = _rot(up, d[:, 5]) @ _rot(long, d[:, 3]) @ _rot(across, d[:, 4])
        T = np.broadcast_to(np.eye(4), (len(d), 4, 4)).copy()
        T[:, :3, :3] = R
        T[:, :3, 3] = d[:, 0:1] * long + d[:, 1:2] * across + d[:, 2:3] * up
        return T

    def T_base_quay(self, t_s: np.ndarray | float) -> np.ndarray:
        """(n, 4, 4) poses of the quay frame in the (moving) base frame."""
        T = self.T_quay_base(t_s)
        R_t = np.swapaxes(T[:, :3, :3], 1, 2)
        out = np.broadcast_to(np.eye(4), T.shape).copy()
        out[:, :3, :3] = R_t
        out[:, :3, 3] = -np.einsum("nij,nj->ni", R_t, T[:, :3, 3])
        return out

    def bollard_in_base(
        self, t_s: np.ndarray | float, p_quay_top: np.ndarray, up_quay: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The bollard's head-top point (n, 3) [m] and axis (n, 3) in the base frame at ``t_s``, from its
        fixed place ``p_quay_top`` (3,) [m] and axis ``up_quay`` (3,) on the quay."""
        T = self.T_base_quay(t_s)
        p = np.einsum("nij,j->ni", T[:, :3, :3], np.asarray(p_quay_top, float)) + T[:, :3, 3]
        up = np.einsum("nij,j->ni", T[:, :3, :3], np.asarray(up_quay, float))
        return p, up
