"""The EGM schema against hand-encoded protobuf wire bytes, and ControllerConfig's validation."""

from __future__ import annotations

import math
import struct

import pytest

from configkit import ConfigError
from controller import egm_schema as egm
from controller.config import ControllerConfig, parse_endpoint


def varint(n: int) -> bytes:
    out = bytearray()
    while True:
        byte, n = n & 0x7F, n >> 7
        out.append(byte | (0x80 if n else 0))
        if not n:
            return bytes(out)


def key(field: int, wire: int) -> bytes:
    return varint(field << 3 | wire)


def sub(field: int, body: bytes) -> bytes:
    return key(field, 2) + varint(len(body)) + body


def double(field: int, value: float) -> bytes:
    return key(field, 1) + struct.pack("<d", value)


def test_a_hand_encoded_egm_robot_parses_field_by_field() -> None:
    header = key(1, 0) + varint(300) + key(2, 0) + varint(123456) + key(3, 0) + varint(2)
    joints = b"".join(double(1, v) for v in (1.5, -2.25, 90.0, 0.0, 45.5, -180.0))  # unpacked, as proto2 sends
    clock = key(1, 0) + varint(12) + key(2, 0) + varint(345000)
    feedback = sub(1, joints) + sub(4, clock)
    data = (
        sub(1, header)
        + sub(2, feedback)
        + sub(4, key(1, 0) + varint(1))  # motors on
        + sub(5, key(1, 0) + varint(3))  # MCI running
        + key(6, 0) + varint(1)  # mciConvergenceMet
        + sub(7, double(1, 3.0))  # testSignals: not in our schema, skipped
        + sub(8, key(1, 0) + varint(2))  # RAPID running
        + double(10, 0.25)
        + key(11, 0) + varint(9)
    )  # fmt: skip
    msg = egm.EgmRobot.FromString(data)
    assert (msg.header.seqno, msg.header.tm, msg.header.mtype) == (300, 123456, egm.MSGTYPE_DATA)
    assert list(msg.feedBack.joints.joints) == [1.5, -2.25, 90.0, 0.0, 45.5, -180.0]
    assert (msg.feedBack.time.sec, msg.feedBack.time.usec) == (12, 345000)
    assert msg.motorState.state == egm.MOTORS_ON and msg.mciState.state == egm.MCI_RUNNING
    assert msg.rapidExecState.state == egm.RAPID_RUNNING and msg.mciConvergenceMet
    assert msg.utilizationRate == 0.25 and msg.moveIndex == 9


def test_packed_joints_parse_too() -> None:
    packed = sub(1, struct.pack("<3d", 1.0, 2.0, 3.0))
    msg = egm.EgmRobot.FromString(sub(2, sub(1, packed)))
    assert list(msg.feedBack.joints.joints) == [1.0, 2.0, 3.0]


def test_an_egm_sensor_serialises_to_the_expected_bytes() -> None:
    msg = egm.EgmSensor()
    msg.header.seqno = 5
    msg.header.tm = 40
    msg.header.mtype = egm.MSGTYPE_CORRECTION
    msg.planned.joints.joints.extend([10.0, -20.5])
    msg.speedRef.joints.joints.extend([0.5, 0.0])
    header = key(1, 0) + varint(5) + key(2, 0) + varint(40) + key(3, 0) + varint(3)
    expected = (
        sub(1, header)
        + sub(2, sub(1, double(1, 10.0) + double(1, -20.5)))
        + sub(3, sub(1, double(1, 0.5) + double(1, 0.0)))
    )
    assert msg.SerializeToString() == expected


def test_the_descriptor_names_the_package_and_field_numbers() -> None:
    fd = egm.file_descriptor()
    assert fd.package == "abb.egm" and fd.syntax == "proto2"
    robot = next(m for m in fd.message_type if m.name == "EgmRobot")
    numbers = {f.name: f.number for f in robot.field}
    assert numbers["rapidExecState"] == 8 and numbers["mciConvergenceMet"] == 6 and numbers["moveIndex"] == 11


def test_default_controller_config_is_loopback_and_valid() -> None:
    cfg = ControllerConfig()
    assert cfg.host == "127.0.0.1" and cfg.comm_timeout_s == pytest.approx(0.1)
    assert cfg.with_endpoint("6511").port == 6511
    assert cfg.with_endpoint("[::1]:7000").host == "::1"


@pytest.mark.parametrize(
    "changes, words",
    [
        ({"host": "0.0.0.0"}, "binds every interface"),
        ({"host": "192.168.125.10"}, "not a loopback"),
        ({"host": "robot.local"}, "not an IP address"),
        ({"port": 70000}, "<= 65535"),
        ({"comm_timeout_cycles": 1}, ">= 2"),
        ({"cycle_s": 0.005}, "multiple of 4 ms"),
        ({"start_tolerance_deg": math.nan}, "finite"),
        ({"tracking_error_deg": math.inf}, "finite"),
        ({"rapid_max_deviation_deg": 0.6}, "<= 0.5 [deg]"),
        ({"rapid_min_segment_s": 0.0}, ">= 0.004"),
        ({"rapid_zone": "z7"}, "one of 'fine'"),
        ({"rapid_speed": "v123"}, "one of 'v5'"),
        ({"tool_name": "1tool"}, "RAPID identifier"),
        ({"tool_mass_kg": 0.0}, ">= 0.001 and <= 60 [kg]"),
        ({"tool_cog_m": (0.0, 0.0)}, "exactly 3 values"),
        ({"tool_inertia_kgm2": (-1.0, 0.0, 0.0)}, ">= 0"),
        ({"port": True}, "an integer"),
    ],
)
def test_bad_settings_are_refused_naming_the_key(changes: dict, words: str) -> None:
    with pytest.raises(ConfigError) as info:
        ControllerConfig(**changes)
    assert next(iter(changes)) in str(info.value) and words in str(info.value)


def test_a_bad_controller_section_of_the_site_file_is_refused_naming_file_and_key(tmp_path) -> None:
    from mooring.config import load_config

    site = tmp_path / "site.toml"
    site.write_text('[app]\nmethod = "3dfm"\n\n[controller]\nhost = "0.0.0.0"\n')
    with pytest.raises(ConfigError) as info:
        load_config(site)
    assert str(site) in str(info.value) and "controller.host" in str(info.value)
    site.write_text(
        '[app]\nmethod = "3dfm"\n\n[controller]\nhost = "192.168.125.10"\nallowed_hosts = ["192.168.125.10"]\n'
    )
    assert load_config(site).controller.host == "192.168.125.10"


def test_a_non_loopback_host_binds_only_when_listed() -> None:
    cfg = ControllerConfig(host="192.168.125.10", allowed_hosts=("192.168.125.10",))
    assert cfg.host == "192.168.125.10"
    with pytest.raises(ConfigError):
        cfg.with_endpoint("10.0.0.1:6510")


def test_endpoint_parsing() -> None:
    assert parse_endpoint("6510", "127.0.0.1") == ("127.0.0.1", 6510)
    assert parse_endpoint("127.0.0.2:1", "x") == ("127.0.0.2", 1)
    with pytest.raises(ConfigError):
        parse_endpoint("127.0.0.1:port", "127.0.0.1")
