"""A ring of live sweeps in shared memory: the receiver process writes, the loop's and the worker's read.

A live sweep's scan (the azimuth window's points, about 1 MB for the OS-1-128's +-45 deg) crosses two
process boundaries on its way to the detector: receiver -> loop -> perception worker. Pickled through a
pipe each time it costs a copy, a pickle and an unpickle per hop (1.4-2.7 ms for the last hop alone,
measured); here the receiver writes the points once into one of :data:`SLOTS` slots of a shared-memory
block, the pipes carry only a :class:`SlotRef` (slot, sequence number, point count), and the reader copies
the points out of the slot, or (the perception worker) reads them in place and checks afterwards that the
slot still holds the sweep (:meth:`SweepSlots.view`, :meth:`SweepSlots.holds`).

Each slot has a header (its sequence number, -1 while being written, and its point count) and room for a
whole sweep (beams x columns points of :data:`perception.sim.SCAN_DTYPE`). A writer marks the slot -1,
writes the points, then its sequence number; a reader checks the number before and after copying, so a
slot the writer came round to again (the reader :data:`SLOTS` sweeps behind) is never read as the sweep it
was: :class:`SweepOverwritten`.
"""

from __future__ import annotations

from dataclasses import dataclass
from multiprocessing import shared_memory

import numpy as np

from perception.scan import Scan
from perception.sim import SCAN_DTYPE

SLOTS = 16  # sweeps in the ring: 1.6 s at 10 Hz before a slot is written again
_HEADER = np.dtype([("seq", "<i8"), ("points", "<i8")])


class SweepOverwritten(RuntimeError):
    """The slot holding a sweep was written again before the sweep was read (the reader fell ``SLOTS``
    sweeps behind the sensor)."""


@dataclass(frozen=True)
class SlotsSpec:
    """How to attach to a ring from another process: the shared block's ``name``, its ``slots`` and the
    points each holds."""

    name: str
    slots: int
    points: int


@dataclass(frozen=True)
class SlotRef:
    """A sweep in the ring: its ``slot``, the writer's sequence number ``seq`` and its point count."""

    slot: int
    seq: int
    points: int


class SweepSlots:
    """The ring (see the module doc): :meth:`create` it in the owning process, :meth:`attach` to it by its
    :attr:`spec` elsewhere; :meth:`writable` + :meth:`publish` write a sweep, :meth:`read` copies one out."""

    def __init__(self, shm: shared_memory.SharedMemory, spec: SlotsSpec, owner: bool) -> None:
        self.shm, self.spec, self.owner = shm, spec, owner
        stride = _HEADER.itemsize + spec.points * SCAN_DTYPE.itemsize
        self.headers = [
            np.ndarray((1,), _HEADER, buffer=shm.buf, offset=k * stride) for k in range(spec.slots)
        ]  # fmt: skip
        self.data = [
            np.ndarray((spec.points,), SCAN_DTYPE, buffer=shm.buf, offset=k * stride + _HEADER.itemsize)
            for k in range(spec.slots)
        ]

    @staticmethod
    def create(points: int, slots: int = SLOTS) -> SweepSlots:
        """A new ring of ``slots`` slots of ``points`` points each (every slot marked empty)."""
        if points <= 0 or slots <= 0:
            raise ValueError(f"a sweep ring needs slots ({slots}) and points per slot ({points}) > 0")
        size = slots * (_HEADER.itemsize + points * SCAN_DTYPE.itemsize)
        shm = shared_memory.SharedMemory(create=True, size=size)
        ring = SweepSlots(shm, SlotsSpec(shm.name, slots, points), owner=True)
        for h in ring.headers:
            h["seq"], h["points"] = -1, 0
        return ring

    @staticmethod
    def attach(spec: SlotsSpec) -> SweepSlots:
        return SweepSlots(shared_memory.SharedMemory(name=spec.name), spec, owner=False)

    def slot_of(self, seq: int) -> int:
        return seq % self.spec.slots

    def writable(self, seq: int) -> np.ndarray:
        """Sweep ``seq``'s slot, marked as being written, as a points array to fill."""
        k = self.slot_of(seq)
        self.headers[k]["seq"] = -1
        return self.data[k]

    def publish(self, seq: int, points: int) -> SlotRef:
        """Sweep ``seq``'s first ``points`` points are written: readable from now on."""
        k = self.slot_of(seq)
        if not 0 < points <= self.spec.points:
            raise ValueError(f"a sweep of {points} points does not fit a slot of {self.spec.points}")
        self.headers[k]["points"] = points
        self.headers[k]["seq"] = seq
        return SlotRef(k, seq, points)

    def holds(self, ref: SlotRef) -> bool:
        """Whether the sweep's slot still holds it (not marked for, or written with, a later sweep)."""
        return int(self.headers[ref.slot]["seq"][0]) == ref.seq

    def read(self, ref: SlotRef) -> np.ndarray:
        """A copy of the sweep's points; :class:`SweepOverwritten` if its slot no longer holds it."""
        points = self.view(ref).copy()
        if not self.holds(ref):
            raise SweepOverwritten(f"sweep {ref.seq}'s slot was written again while it was read")
        return points

    def view(self, ref: SlotRef) -> np.ndarray:
        """The sweep's points in their slot, not copied (:class:`SweepOverwritten` if the slot no longer
        holds it): they stay the sweep's until the writer comes round to the slot, :data:`SLOTS` sweeps
        later, so a reader that used them checks :meth:`holds` afterwards (the worker, after the frame's
        work: a copy of the window cost 0.25-0.6 ms of it, measured)."""
        if not self.holds(ref):
            raise SweepOverwritten(f"sweep {ref.seq}'s slot was written again before it was read")
        return self.data[ref.slot][: ref.points]

    def close(self) -> None:
        """Detach (and, in the owning process, remove the block)."""
        self.headers, self.data = [], []
        try:
            self.shm.close()
        except BufferError:  # a view of a slot still held somewhere: the block goes with the process
            pass
        if self.owner:
            self.shm.unlink()


@dataclass(frozen=True)
class SharedScan:
    """A live sweep's scan in a ring: the ring (``slots``), where (``ref``) and its layout (``width`` x
    ``height``, column-major, ``source``), and the stagger its points assume (``pixel_shift``)."""

    slots: SlotsSpec
    ref: SlotRef
    width: int
    height: int
    source: str
    pixel_shift: tuple[int, ...] = (0,)

    def scan(self, ring: SweepSlots, copy: bool = True) -> Scan:
        """The scan, its points copied out of ``ring`` (:class:`SweepOverwritten` if no longer there);
        ``copy`` False: a view of its slot (:meth:`SweepSlots.view`: check :meth:`SweepSlots.holds` after
        using it)."""
        if ring.spec.name != self.slots.name:
            raise ValueError(f"the sweep is in ring {self.slots.name}, not {ring.spec.name}")
        points = ring.read(self.ref) if copy else ring.view(self.ref)
        return Scan(points=points, width=self.width, height=self.height, order="column-major", source=self.source)
