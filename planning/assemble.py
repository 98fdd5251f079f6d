"""Chaining rest-to-rest pieces (joint segments, Cartesian lines, dwells) into one sampled Trajectory."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planning.errors import PiecesDoNotJoin
from planning.types import Trajectory

_JOIN_TOL_RAD = 1e-8  # consecutive pieces must share their boundary state to this


@dataclass(frozen=True)
class Piece:
    """One stretch of joint samples at the common period: ``q`` [rad], ``qd`` [rad/s], ``qdd``
    [rad/s^2], each (n, nq), belonging to trajectory phase ``phase``."""

    name: str
    phase: str
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


def assemble(
    pieces: list[Piece], dt_s: float, joint_names: tuple[str, ...]
) -> tuple[Trajectory, dict[str, tuple[int, int]]]:
    """The trajectory of ``pieces`` in order, and each piece's sample range ``[start, stop)``.

    Each piece after the first drops its first sample (the previous piece's last, the shared rest state);
    a piece's returned range includes that shared sample, phases' ranges do not overlap.
    """
    q, qd, qdd = [pieces[0].q], [pieces[0].qd], [pieces[0].qdd]
    ranges = {pieces[0].name: (0, len(pieces[0].q))}
    phases = {pieces[0].phase: (0, len(pieces[0].q))}
    stop = len(pieces[0].q)
    for before, piece in zip(pieces, pieces[1:]):
        gap = float(np.abs(piece.q[0] - before.q[-1]).max())
        if gap > _JOIN_TOL_RAD:
            raise PiecesDoNotJoin(before.name, piece.name, gap)
        q.append(piece.q[1:])
        qd.append(piece.qd[1:])
        qdd.append(piece.qdd[1:])
        ranges[piece.name] = (stop - 1, stop + len(piece.q) - 1)
        first = phases.get(piece.phase, (stop, stop))[0]
        stop += len(piece.q) - 1
        phases[piece.phase] = (first, stop)
    q_all = np.concatenate(q)
    trajectory = Trajectory(
        t=np.arange(len(q_all)) * dt_s,
        q=q_all,
        qd=np.concatenate(qd),
        qdd=np.concatenate(qdd),
        dt_s=dt_s,
        joint_names=joint_names,
        phases=phases,
    )
    return trajectory, ranges
