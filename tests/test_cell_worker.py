"""Perception in a worker process (``mooring.cell.worker``): the same frames as inline, the newest-first
rule, and a worker that raises or dies reaching the loop as a clean abort. Each worker takes a few seconds
to start (imports, the pipeline, a warm-up frame); nothing here asserts wall-clock speed."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from mooring.cell.attempts import motion_for, sim_world, start_pose
from mooring.cell.config import sea_state
from mooring.cell.frames import (
    DroppedFrame,
    FrameJob,
    FrameWork,
    InlinePerception,
    JointHistory,
    NewestFirst,
    PerceivedFrame,
    PerceptionFailed,
    PlanKey,
    Processed,
    WorkerPerception,
)
from mooring.cell.motion import REST_TOL
from mooring.cell.run import CellLoop, SimSource
from mooring.cell.worker import ProcessPerception, SimRecipe, WorkerRecipe
from mooring.pipeline import MooringPipeline

SEA, SEED, METHOD, N_FRAMES = "calm", 0, "3dfm", 40
WAIT_S = 120.0  # a bound on waiting for the worker's answer (a hang fails the test instead of blocking it)


@pytest.fixture(scope="module")
def app() -> MooringPipeline:
    return MooringPipeline.from_config(None)


def _recipe(app: MooringPipeline) -> WorkerRecipe:
    loop = app.config.cell.loop
    q0 = start_pose(app, sea_state(SEA))
    return WorkerRecipe.of(app, METHOD, loop, q0, SimRecipe(motion_for(sea_state(SEA), SEED), SEED, N_FRAMES))


def _jobs(app: MooringPipeline, source: SimSource, n: int) -> list[FrameJob]:
    """Frames 0..n-1 as the loop plans them before a track (straight below), the arm standing still at
    the start pose, the ROI at the cell's nominal head top, each handed over when its window is in."""
    q0 = start_pose(app, sea_state(SEA))
    hist = JointHistory(np.array([0.0]), q0[None, :])
    jobs = []
    for k in range(n):
        key = PlanKey(k, None, app.config.cell.loop.window_processing)
        planned = source.plan(*key)
        assert planned is not None
        jobs.append(FrameJob(planned, hist, planned.t_ready_s, app.cell.p_base_head_top, key))
    return jobs


def _collect(perception: NewestFirst, n: int) -> list[Processed]:
    done: list[Processed] = []
    deadline = time.monotonic() + WAIT_S
    while len(done) < n and time.monotonic() < deadline:
        done += perception.completed()
        time.sleep(0.002)
    return done


def test_the_process_gives_the_inline_measurements_of_the_same_frames(app: MooringPipeline) -> None:
    loop = app.config.cell.loop
    world = sim_world(app, motion_for(sea_state(SEA), SEED), loop, SEED)
    source = SimSource(world.lidar, loop, N_FRAMES)
    jobs = _jobs(app, source, 3)
    inline = InlinePerception(FrameWork(app, METHOD))
    for job in jobs:
        inline.submit(job)
    expected = inline.completed()
    with ProcessPerception(_recipe(app)) as worker:
        got: list[Processed] = []
        for job in jobs:  # one at a time: a busy worker would skip to the newest
            worker.submit(job)
            got += _collect(worker, 1)
    assert len(got) == len(expected) == 3
    found = 0
    for e, g in zip(expected, got, strict=True):
        assert isinstance(e, PerceivedFrame) and isinstance(g, PerceivedFrame)
        assert g.job is e.job and g.frame is None
        de, dg = e.result.detection, g.result.detection
        assert dg.found == de.found and dg.reason == de.reason
        np.testing.assert_array_equal(dg.p_lidar, de.p_lidar)
        np.testing.assert_array_equal(g.q_frame, e.q_frame)
        me, mg = e.result.measurement, g.result.measurement
        assert (me is None) == (mg is None)
        if me is not None and mg is not None:
            found += 1
            assert mg.t_s == me.t_s and mg.sigma_m == me.sigma_m
            np.testing.assert_array_equal(mg.p_top_base, me.p_top_base)
            np.testing.assert_array_equal(mg.up_base, me.up_base)
        assert (g.look_shift_base is None) == (e.look_shift_base is None)
    assert found >= 2  # the comparison is about measurements, not about three misses


def test_a_busy_process_skips_to_the_newest_frame(app: MooringPipeline) -> None:
    loop = app.config.cell.loop
    world = sim_world(app, motion_for(sea_state(SEA), SEED), loop, SEED)
    jobs = _jobs(app, SimSource(world.lidar, loop, N_FRAMES), 3)
    with ProcessPerception(_recipe(app)) as worker:
        for job in jobs:  # the first is sent at once; the next two wait while it runs
            worker.submit(job)
        got = _collect(worker, 3)
    assert [type(p) for p in got] == [PerceivedFrame, DroppedFrame, PerceivedFrame]
    assert [p.job for p in got] == jobs


def test_a_busy_thread_worker_follows_the_same_newest_first_rule(app: MooringPipeline) -> None:
    """The thread worker (the same ``NewestFirst`` queue) on a work that blocks until released: the first
    job runs, the second is overtaken by the third; a job's exception reaches the loop as a failure."""
    import threading

    loop = app.config.cell.loop
    world = sim_world(app, motion_for(sea_state(SEA), SEED), loop, SEED)
    jobs = _jobs(app, SimSource(world.lidar, loop, N_FRAMES), 4)
    release = threading.Event()

    def work(job: FrameJob) -> PerceivedFrame:
        assert release.wait(WAIT_S)
        if job is jobs[3]:
            raise RuntimeError("the detector broke")
        return PerceivedFrame(job, None, None, None, None)  # type: ignore[arg-type]

    worker = WorkerPerception(work)
    try:
        for job in jobs[:3]:
            worker.submit(job)
        assert worker.completed() == [] and worker.in_flight == 3  # never waits
        release.set()
        got = _collect(worker, 3)
        assert [type(p) for p in got] == [PerceivedFrame, DroppedFrame, PerceivedFrame]
        assert [p.job for p in got] == jobs[:3]
        worker.submit(jobs[3])
        with pytest.raises(PerceptionFailed, match="the detector broke"):
            _collect(worker, 1)
    finally:
        worker.close()


def test_a_frame_the_worker_raises_on_is_a_perception_failure_naming_its_error(app: MooringPipeline) -> None:
    loop = app.config.cell.loop
    world = sim_world(app, motion_for(sea_state(SEA), SEED), loop, SEED)
    job = _jobs(app, SimSource(world.lidar, loop, N_FRAMES), 1)[0]
    bad = FrameJob(job.planned, JointHistory(np.array([0.0]), np.zeros((1, 2))), job.t_s, job.p_roi_base, job.key)
    with ProcessPerception(_recipe(app)) as worker:
        worker.submit(bad)  # two joints for a six-joint arm: the worker's kinematics refuse it
        with pytest.raises(PerceptionFailed, match="the perception worker failed on the frame from t = 0.000 s: "):
            _collect(worker, 1)
        assert worker.process.is_alive()  # it reported the error and waits for the next job
    assert not worker.process.is_alive()


def test_a_worker_that_cannot_start_is_refused_before_any_frame(app: MooringPipeline) -> None:
    import dataclasses

    wrong = dataclasses.replace(_recipe(app), joint_names=("a", "b"))
    with pytest.raises(PerceptionFailed, match="could not start: ValueError: the worker's arm"):
        ProcessPerception(wrong)


def test_a_worker_dying_mid_attempt_aborts_it_with_the_reason_and_the_arm_returns(app: MooringPipeline) -> None:
    """The loop stepped by hand (about real time, so frames come back), the worker killed once the
    bollard is tracked: the attempt aborts with the worker's death as its reason, lifts and returns, and
    is never placed."""
    loop = app.config.cell.loop
    world = sim_world(app, motion_for(sea_state(SEA), SEED), loop, SEED)
    n = int(np.ceil((loop.timeout_s + 15.0) * loop.frame_rate_hz))
    q0 = start_pose(app, sea_state(SEA))
    worker = ProcessPerception(_recipe(app))
    with CellLoop(
        app, SimSource(world.lidar, loop, n), loop, app.config.cell.tracker, METHOD, q0, False, True, worker
    ) as cell:
        deadline = time.monotonic() + WAIT_S
        while not cell.tracker.initialized and time.monotonic() < deadline:
            assert cell.step() is not None
            time.sleep(loop.dt_s)
        assert cell.tracker.initialized and cell.placement.result.outcome is None
        os.kill(worker.process.pid or 0, signal.SIGKILL)
        while cell.step() is not None:
            pass
    result = cell.result()
    assert result.outcome.outcome == "aborted" and result.outcome.release_index is None
    assert result.outcome.reason is not None and "the perception worker failed" in result.outcome.reason
    assert "died (exit code -9)" in result.outcome.reason
    assert cell.placement.phase == "done"  # back at rest, by the return's own criterion
    assert np.abs(result.samples[-1].q - cell.placement.q_home).max() < REST_TOL  # [rad]
    assert np.abs(result.samples[-1].qd).max() < REST_TOL  # [rad/s] (a stop, not a return, ends at 1e-9)
    assert not worker.process.is_alive()


def test_a_worker_that_does_not_answer_in_time_is_a_perception_failure(app: MooringPipeline) -> None:
    import dataclasses

    loop = app.config.cell.loop
    world = sim_world(app, motion_for(sea_state(SEA), SEED), loop, SEED)
    job = _jobs(app, SimSource(world.lidar, loop, N_FRAMES), 1)[0]
    with ProcessPerception(dataclasses.replace(_recipe(app), delay_s=30.0), answer_timeout_s=0.5) as worker:
        worker.submit(job)  # the worker sleeps 30 s on it: hung, as far as the loop can tell
        with pytest.raises(PerceptionFailed, match="from t = 0.000 s: it has not answered for 0.5 s"):
            _collect(worker, 1)
    assert not worker.process.is_alive()  # terminated by close, not waited for


def test_a_head_expected_above_the_lidar_is_not_seen_not_an_error(app: MooringPipeline) -> None:
    """A rough sea's heave (or the arm lifted) can put the predicted head level with or above the lidar: the
    frame is not found, with the reason, where it had raised a ConfigError out of the attempt (the ROI's
    expected depth must be > 0)."""
    from pathlib import Path

    from mooring.cell.measure import process_frame
    from perception.io import read_pcd

    scan = read_pcd(Path(__file__).resolve().parents[1] / "data" / "scans" / "point_cloud_54.pcd")
    q0 = np.zeros(6)
    for depth in (-0.05, 0.0):
        res = process_frame(app, scan, 0.0, lambda t: np.tile(q0, (len(t), 1)), METHOD, depth)
        assert not res.detection.found and res.measurement is None
        assert res.detection.reason is not None and "above the lidar" in res.detection.reason
    res = process_frame(app, scan, 0.0, lambda t: np.tile(q0, (len(t), 1)), METHOD, 1.2)
    assert res.detection.found  # the same scan with the head expected 1.2 m below: seen
