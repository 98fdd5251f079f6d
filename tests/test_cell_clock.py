"""The live loop's clock is the controller's time stamps, not a count of answered cycles: a cycle the
loop did not answer moves its time on with the world's (the bollard predicted for when the arm is there)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

import robots
from controller.streamer import EgmStreamer, _Session
from mooring.cell.config import LoopConfig
from mooring.cell.live import CellFeed
from mooring.cell.motion import OnlinePlacement
from planning.config import load_config
from planning.task import nominal_bollard
from robots.cell import load_cell


def _msg(tm_ms: int) -> SimpleNamespace:
    return SimpleNamespace(header=SimpleNamespace(tm=tm_ms))


def test_the_controller_clock_unwraps_its_milliseconds_and_never_runs_back() -> None:
    ss = _Session()
    for tm in (4_294_967_288, 4_294_967_292, 0, 4, 16):  # 2^32 - 8 ms on: it wraps, then 12 ms go by in one step
        EgmStreamer._controller_clock(_msg(tm), ss)
    assert ss.t_controller_s == pytest.approx(0.024)
    EgmStreamer._controller_clock(_msg(12), ss)  # an older message overtaken by a newer one
    assert ss.t_controller_s == pytest.approx(0.024)


def test_the_placement_takes_the_controllers_clock_when_cycles_were_not_answered() -> None:
    robot, cell = robots.load("abb_irb4600"), load_cell()
    loop = LoopConfig(search_radius_m=0.0)
    op = OnlinePlacement(robot, cell, nominal_bollard(cell), load_config(), loop, robot.q_observe)
    for k in range(1, 6):
        op.set_clock((k - 1) * loop.dt_s)
        assert op.step(None).t_s == pytest.approx(k * loop.dt_s)  # one cycle per step: nothing moves on
    assert not any("clock" in e for _, e in op.result.events)
    op.set_clock(8 * loop.dt_s)  # three cycles went by unanswered
    assert op.step(None).t_s == pytest.approx(9 * loop.dt_s)
    assert any("controller's clock is 12.0 ms ahead" in e for _, e in op.result.events)
    op.set_clock(2 * loop.dt_s)  # never back
    assert op.step(None).t_s == pytest.approx(10 * loop.dt_s)


class _Cell:
    """What CellFeed needs of a CellLoop: it records each step's feedback and time."""

    def __init__(self) -> None:
        self.robot = SimpleNamespace(nq=6)
        self.loop = LoopConfig()
        self.q_start = np.zeros(6)
        self.steps: list[tuple[np.ndarray, float | None]] = []

    def step(self, q: np.ndarray, t_s: float | None = None) -> SimpleNamespace:
        self.steps.append((q, t_s))
        return SimpleNamespace(q=np.zeros(6), qd=np.zeros(6))


def test_the_cell_feed_steps_the_loop_on_the_controllers_time_from_the_start_sample() -> None:
    cell = _Cell()
    feed = CellFeed(cell)  # type: ignore[arg-type]
    feed.next(np.zeros(6), 10.0)  # the start sample: the loop's t = 0 is this feedback's time
    feed.next(np.ones(6), 10.004)
    feed.next(np.ones(6), 10.016)  # two cycles lost
    assert [t for _, t in cell.steps] == pytest.approx([0.004, 0.016])
    assert np.allclose(cell.steps[0][0], np.radians(1.0))
