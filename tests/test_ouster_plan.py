"""Every place a scan enters takes the real sensor: ``mooring.plan`` and ``perception.evaluate`` on the
bundled Ouster captures (no bollard in them: exit 3, found in no run), the frame conventions, and the
refusals of a capture without its metadata or a frame it does not hold."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mooring.plan import main as plan
from perception.evaluate import main as evaluate
from perception.ouster.frames import frame_scan, to_lidar_frame
from perception.ouster.meta import load_meta
from perception.ouster.sources import FrameStream, capture_packets

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data" / "ouster"
CAP64, META64 = DATA / "OS-1-64_1024x10_fw20.pcap", DATA / "OS-1-64_sensor_config_reduced.json"
CAP128, META128 = DATA / "OS-1-128_v2.3.0_1024x10_lb_n3.pcap", DATA / "OS-1-128_v2.3.0_1024x10.json"


@pytest.mark.parametrize("capture, meta, frame", [(CAP64, META64, 0), (CAP128, META128, 2)])
@pytest.mark.parametrize("method", ["mfcm", "3dfm"])
def test_plan_on_a_capture_without_a_bollard_exits_3(
    tmp_path: Path, capture: Path, meta: Path, frame: int, method: str, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "plan.json"
    argv = [str(capture), "--meta", str(meta), "--frame", str(frame), "--method", method, "--json", str(out)]
    assert plan(argv) == 3
    err = capsys.readouterr().err
    assert err.startswith("error: no bollard found") and err.count("\n") == 1
    assert json.loads(out.read_text())["bollard"]["found"] is False


@pytest.mark.parametrize(
    "argv, match",
    [
        ([str(CAP64)], "give its sensor metadata with --meta"),
        ([str(CAP64), "--meta", str(META64), "--frame", "1"], "--frame 1 is past the 1 complete frame(s)"),
        ([str(CAP64), "--meta", str(META128)], "12608-byte lidar packet 1"),
        ([str(ROOT / "data/scans/point_cloud_54.pcd"), "--frame", "1"], "--frame chooses a frame of a .pcap"),
    ],
)
def test_plan_refuses_a_capture_it_cannot_use(argv: list[str], match: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert plan(argv) == 2
    err = capsys.readouterr().err
    assert match in err and err.count("\n") == 1 and "Traceback" not in err


def test_evaluate_on_a_capture_finds_no_bollard(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = [str(CAP128), "--meta", str(META128), "--seeds", "0-1", "--workers", "1", "--no-progress"]
    assert evaluate([*argv, "--out", str(tmp_path / "ev")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "mfcm: 2 seed(s), found 0/6 runs" in lines[0] and "3dfm: 2 seed(s), found 0/6 runs" in lines[1]


def test_the_lidar_frame_is_the_sensor_frame_turned_half_about_z() -> None:
    """The project's lidar frame (the dataset's: destaggered column 0 at azimuth +3.2 deg on the OS-1-64,
    perception.sim's measured offset) is Ouster's lidar frame: the SDK's sensor frame turned by 180 deg
    about z and 36.18 mm lower (the metadata's lidar_to_sensor_transform)."""
    meta = load_meta(META64)
    assert np.allclose(meta.T_sensor_lidar[:3, :3], np.diag([-1.0, -1.0, 1.0]))
    assert meta.T_sensor_lidar[2, 3] == pytest.approx(0.03618)
    frame = next(iter(FrameStream(capture_packets(CAP64, meta), meta, "cap")))
    sensor = frame_scan(frame, meta)
    lidar = to_lidar_frame(sensor, meta)
    v = sensor.valid
    assert (lidar.valid == v).all()
    d = lidar.xyz[v] - sensor.xyz[v] * np.array([-1.0, -1.0, 1.0])
    assert np.allclose(d, [0.0, 0.0, -0.03618], atol=1e-5)
    az0 = np.degrees(meta.column_azimuth_rad()[0])
    assert 2.0 < az0 < 4.0  # the dataset's scans: +3.19 deg (perception.sim.SimConfig.azimuth_offset_deg)
