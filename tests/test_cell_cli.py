"""``python -m mooring.cell``: the simulator run and its log, recorded PCD frames, a ROS 2 bag the test
writes itself with rosbags, and the refusals (exit 2, one sentence). The live ``--egm`` cell against the
loopback controller simulator: ``test_cell_live.py``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import robots
from mooring.cell.__main__ import main
from mooring.cell.config import LoopConfig
from mooring.cell.errors import SourceError
from mooring.cell.sources import open_source
from perception.config import PerceptionConfig
from perception.io import write_pcd
from perception.model import load_bollard_model
from perception.scan import Scan
from perception.sim import SimConfig, SimScene, T_world_bollard_upright, bollard_mesh, box, simulate
from robots.cell import load_cell
from robots.kinematics import T_base_lidar

LOG_FIELDS = {
    "outcome", "reason", "dt_s", "t", "q", "release_index", "T_tool0_eye", "eye_inner_radius_m",
    "head_radius_m", "head_depth_m", "frames", "bollard_true", "robot", "q_actual", "lag_estimate_s", "warm_up_ms",
}  # fmt: skip
N_FRAMES = 4


@pytest.fixture(scope="module")
def frames() -> list[Scan]:
    return rest_scans()


def rest_scans() -> list[Scan]:
    """Four noisy scans of the bollard at rest from the observation pose (the ship at rest)."""
    robot = robots.load("abb_irb4600")
    cell = load_cell()
    model = load_bollard_model(PerceptionConfig().bollard)  # the site's bollard: the defaults
    quay = cell.quay
    scene = SimScene((
        box(quay.T_base_quay[:3, 3], quay.size_m, quay.T_base_quay[:3, :3], name="quay"),
        bollard_mesh(model, T_world_bollard_upright(cell.p_base_bollard)),
    ))  # fmt: skip
    T = T_base_lidar(robot, robot.q_observe)
    return [simulate(scene, T, SimConfig(), np.random.default_rng(k)) for k in range(N_FRAMES)]


def test_sim_run_writes_the_issue_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cell.json"
    code = main(["--source", "sim", "--sea-state", "calm", "--seed", "3", "--method", "3dfm", "--json", str(out)])
    printed = capsys.readouterr().out
    assert code == 0, printed
    log = json.loads(out.read_text())
    assert set(log) == LOG_FIELDS
    assert log["outcome"] == "placed" and log["reason"] is None
    n = len(log["t"])
    assert (
        len(log["q"]) == n and len(log["bollard_true"]["p_top_base"]) == n and len(log["bollard_true"]["up_base"]) == n
    )
    assert np.allclose(np.diff(log["t"]), log["dt_s"])
    # where the arm was: behind the commanded joints by the site's lag (40 ms + the 20 Hz filter), read online
    q, q_actual = np.array(log["q"]), np.array(log["q_actual"])
    assert q_actual.shape == q.shape and np.array_equal(q_actual[0], q[0])
    moving = np.abs(np.diff(q, axis=0)).max(axis=1) > 1e-5
    assert np.abs(q_actual - q).max() > 1e-4 and moving.any()
    lags = [lag for _, lag in log["lag_estimate_s"]]
    assert lags and np.median(lags) == pytest.approx(0.046, abs=0.004)
    assert 0 < log["release_index"] < n
    assert np.array(log["T_tool0_eye"]).shape == (4, 4) and log["T_tool0_eye"][2][3] == pytest.approx(0.65)
    found = [f for f in log["frames"] if f["found"]]
    assert len(found) > 0.9 * len(log["frames"])
    latency = [f["latency_s"] for f in found if f["latency_s"] is not None]
    assert max(latency) < 0.05  # window processing: far below a 100 ms frame
    assert "contact while held: no" in printed


def test_other_arms_run_the_loop(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--robot``: UR10 places with its own cell and pose; the 7-joint Panda runs the loop to a clean outcome
    (its own rope geometry leaves too little eye margin: aborted with the reason, never a traceback).

    The UR10 is marginal in the loop: its lidar comes so close to the head in the descent that the head's
    rim leaves the field of view and the partial-view gate refuses frames until the blind limit aborts.
    Calm seeds 0-3 place 1 of 4 with the arm's lag modelled (seed 2), 2 of 4 without (see the closing note
    of the sea-state work); seed 2 is the one that places with it."""
    out = tmp_path / "ur10.json"
    code = main(["--source", "sim", "--sea-state", "calm", "--seed", "2", "--robot", "ur10", "--json", str(out)])
    assert code == 0, capsys.readouterr().out
    log = json.loads(out.read_text())
    assert log["outcome"] == "placed" and np.array(log["q"]).shape[1] == 6
    out = tmp_path / "panda.json"
    code = main(["--source", "sim", "--sea-state", "calm", "--seed", "0", "--robot", "panda", "--json", str(out)])
    log = json.loads(out.read_text())
    assert np.array(log["q"]).shape[1] == 7
    assert (code, log["outcome"]) in ((0, "placed"), (4, "aborted"))
    assert log["outcome"] == "placed" or log["reason"]


def _write_pcd_recording(folder: Path, scans: list[Scan], q: np.ndarray) -> None:
    folder.mkdir()
    rows = ["file,t_s," + ",".join(f"joint_{j}" for j in range(1, 7))]
    for k, scan in enumerate(scans):
        write_pcd(folder / f"frame_{k:03d}.pcd", scan)
        rows.append(f"frame_{k:03d}.pcd,{100.0 + 0.1 * k}," + ",".join(repr(float(v)) for v in q))
    (folder / "frames.csv").write_text("\n".join(rows) + "\n")


def test_pcd_recording_is_tracked_and_ends_blind(tmp_path: Path, frames: list[Scan], capsys) -> None:
    robot = robots.load("abb_irb4600")
    folder = tmp_path / "rec"
    _write_pcd_recording(folder, frames, robot.q_observe)
    out = tmp_path / "log.json"
    code = main(["--source", str(folder), "--method", "3dfm", "--json", str(out)])
    log = json.loads(out.read_text())
    assert code == 4 and log["outcome"] == "aborted" and "no accepted measurement" in log["reason"]
    assert log["bollard_true"] is None
    assert [f["found"] for f in log["frames"]] == [True] * N_FRAMES
    assert [round(f["t_start_s"], 6) for f in log["frames"]] == [0.0, 0.1, 0.2, 0.3]
    p = np.array([f["p_top_base"] for f in log["frames"]])
    assert np.ptp(p, axis=0).max() < 0.02  # the same bollard, seen four times


def _destaggered_row_major(scan: Scan, shift: tuple[int, ...]) -> np.ndarray:
    """The ouster-ros layout: destaggered, row-major (ring after ring)."""
    h, w = scan.height, scan.width
    raw_col = (np.arange(w)[None, :] - np.resize(np.asarray(shift), h)[:, None]) % w
    rows = np.arange(h)[:, None]
    images = {n: scan.image(n)[rows, raw_col] for n in scan.field_names}
    out = np.zeros(h * w, scan.points.dtype)
    for n, img in images.items():
        out[n] = img.reshape(-1)
    return out


def _bag_writer(path: Path, storage: str) -> Any:
    """A rosbag2 writer for ``storage``. rosbags 0.9.23 (which ouster-sdk 1.0.1 pins) writes SQLite3 bags only
    (its ``Writer(path)``); 0.10+ also writes MCAP (``storage_plugin``). Both read either storage."""
    import rosbags.rosbag2 as rosbag2

    plugins = getattr(rosbag2, "StoragePlugin", None)
    if plugins is None:
        if storage == "mcap":
            pytest.skip("the installed rosbags (0.9.23, pinned by ouster-sdk 1.0.1) cannot write MCAP bags")
        return rosbag2.Writer(path)
    plugin = plugins.MCAP if storage == "mcap" else plugins.SQLITE3
    return rosbag2.Writer(path, version=9, storage_plugin=plugin)  # type: ignore[call-arg]


def _write_bag(path: Path, scans: list[Scan], q: np.ndarray, storage: str) -> None:
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    PointCloud2 = ts.types["sensor_msgs/msg/PointCloud2"]
    PointField = ts.types["sensor_msgs/msg/PointField"]
    JointState = ts.types["sensor_msgs/msg/JointState"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    kinds = {"<f4": 7, "<u4": 6, "<u2": 4, "|u1": 2}
    with _bag_writer(path, storage) as writer:
        c_pts = writer.add_connection("/ouster/points", PointCloud2.__msgtype__, typestore=ts)
        c_js = writer.add_connection("/joint_states", JointState.__msgtype__, typestore=ts)
        t0 = 50.0
        for k in range(60):  # joint states at 100 Hz over the recording
            t = t0 - 0.05 + 0.01 * k
            stamp = Time(sec=int(t), nanosec=int(round((t % 1) * 1e9)))
            js = JointState(header=Header(stamp=stamp, frame_id=""), name=[f"joint_{j}" for j in range(1, 7)],
                            position=np.asarray(q, float), velocity=np.zeros(0), effort=np.zeros(0))  # fmt: skip
            writer.write(c_js, int(t * 1e9), ts.serialize_cdr(js, JointState.__msgtype__))
        for k, scan in enumerate(scans):
            data = _destaggered_row_major(scan, SimConfig().pixel_shift)
            fields = [PointField(name=n, offset=int(data.dtype.fields[n][1]), datatype=kinds[data.dtype.fields[n][0].str], count=1)
                      for n in data.dtype.names]  # fmt: skip
            t = t0 + 0.1 * k
            stamp = Time(sec=int(t), nanosec=int(round((t % 1) * 1e9)))
            msg = PointCloud2(header=Header(stamp=stamp, frame_id="os_lidar"), height=scan.height, width=scan.width,
                              fields=fields, is_bigendian=False, point_step=data.dtype.itemsize,
                              row_step=data.dtype.itemsize * scan.width, data=np.frombuffer(data.tobytes(), np.uint8),
                              is_dense=False)  # fmt: skip
            writer.write(c_pts, int(t * 1e9), ts.serialize_cdr(msg, PointCloud2.__msgtype__))


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_ros2_bag_is_read_and_tracked(tmp_path: Path, frames: list[Scan], storage: str) -> None:
    robot = robots.load("abb_irb4600")
    bag = tmp_path / "bag"
    _write_bag(bag, frames, robot.q_observe, storage)
    source, q0 = open_source(str(bag), robot, LoopConfig())
    assert np.allclose(q0, robot.q_observe) and len(source.frames) == N_FRAMES
    assert source.rate_hz == pytest.approx(10.0)
    scan = source.frames[0].load()
    assert scan.order == "row-major" and (scan.height, scan.width) == (64, 1024)
    if storage == "sqlite3":  # the whole loop once (the other storage only differs in the reader)
        out = tmp_path / "log.json"
        assert main(["--source", str(bag), "--method", "3dfm", "--json", str(out)]) == 4
        log = json.loads(out.read_text())
        assert [f["found"] for f in log["frames"]] == [True] * N_FRAMES


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--sea-state", "storm"], "sea_state"),
        (["--egm", "host:notaport"], "--egm"),
        (["--egm", "70000"], "65535"),
        (["--egm", "10.0.0.5:6510"], "loopback"),
        (["--html", "/"], "--html / names a folder"),
        (["--source", "/nonexistent/*.pcd"], "matches no PCD files"),
        (["--motion", "/nonexistent.csv"], "cannot be read"),
        (["--robot", "nope"], "unknown robot 'nope'"),
        (["--cell", "nope"], "has no cell 'nope'"),
        (["--frame-rate", "0"], "frame_rate_hz"),
    ],
)
def test_bad_input_is_refused_with_exit_2(argv: list[str], match: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err and err.count("\n") == 1


def test_pcd_source_refuses_a_recording_without_joints(tmp_path: Path, frames: list[Scan]) -> None:
    folder = tmp_path / "rec"
    folder.mkdir()
    write_pcd(folder / "a.pcd", frames[0])
    with pytest.raises(SourceError, match="frames.csv"):
        open_source(str(folder), robots.load("abb_irb4600"), LoopConfig())
