"""What planning hands to the rest of the stack."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Trajectory:
    """A joint trajectory sampled at a fixed period.

    ``t`` [s] (N,), ``q`` [rad] (N, nq), ``qd`` [rad/s], ``qdd`` [rad/s^2]; ``dt_s`` the sample period [s];
    ``phases`` maps a phase name (``approach``, ``descend``, ``release``, ``retreat``) to its
    ``(start, stop)`` sample indices (stop exclusive).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    dt_s: float
    joint_names: tuple[str, ...]
    phases: dict[str, tuple[int, int]] = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return float(self.t[-1]) if len(self.t) else 0.0


@dataclass(frozen=True)
class Plan:
    """A planning result: ``ok`` with a verified trajectory, or a refusal with ``reason``."""

    ok: bool
    reason: str | None = None
    trajectory: Trajectory | None = None
    report: dict = field(default_factory=dict)  # checks and figures (max deviation, margins, durations)
