"""The sensor's metadata (the JSON the sensor serves, ``ouster-cli source HOST save`` or the SDK's files),
read with the SDK's ``SensorInfo`` and reduced to what the stack uses: the image's size, the packet layout,
the per-row pixel shifts, the beam angles, the lidar-to-sensor transform and the column azimuths."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from perception.io import InputFileError, read_regular_file
from perception.ouster.errors import OusterMetaError

MAX_META_BYTES = 4 * 1024 * 1024  # a metadata file is a few kB to about 100 kB [bytes]


@dataclass(frozen=True)
class SensorMeta:
    """One sensor's metadata. Angles [deg], lengths [m], times [s]; ``info`` is the SDK's ``SensorInfo``.

    ``pixel_shift`` is the per-row stagger (``destagger: img[r, c] = raw[r, (c - shift[r]) % width]``);
    ``T_sensor_lidar`` the metadata's ``lidar_to_sensor_transform`` (translation in metres);
    ``column_azimuth_rad`` the azimuth [rad] of each destaggered column in the *lidar* frame (about +z
    from +x, measured on the SDK's own beam directions).
    """

    source: str
    info: Any = field(repr=False)
    beams: int
    columns: int
    frame_rate_hz: float
    profile: str
    lidar_mode: str
    packet_bytes: int
    columns_per_packet: int
    column_window: tuple[int, int]
    pixel_shift: tuple[int, ...]
    beam_altitude_deg: np.ndarray = field(repr=False)
    beam_azimuth_deg: np.ndarray = field(repr=False)
    T_sensor_lidar: np.ndarray = field(repr=False)
    serial: str = ""
    init_id: int = 0
    firmware: str = ""

    @property
    def format(self) -> Any:
        """The SDK's ``PacketFormat`` of this metadata."""
        from ouster.sdk import core

        return core.PacketFormat(self.info)

    def xyz_lut(self) -> XyzLut:
        """The SDK's ``XYZLut`` for the sensor frame (no extrinsics) as its affine tables (:class:`XyzLut`)."""
        return XyzLut.of(self)

    @property
    def T_lidar_sensor(self) -> np.ndarray:
        """The sensor frame -> the lidar frame (the project's and the dataset's), 4x4 [m]."""
        return np.linalg.inv(self.T_sensor_lidar)

    @property
    def column_period_s(self) -> float:
        """Time between two columns [s]."""
        return 1.0 / (self.frame_rate_hz * self.columns)

    def describe(self) -> str:
        """One line: ``OS-1-128 122201000998, 128 x 1024 at 10 Hz, RNG15_RFL8_NIR8 (8448-byte packets)``."""
        who = " ".join(p for p in (self.info.prod_line, self.serial) if p) or "an Ouster sensor"
        return (
            f"{who}, {self.beams} x {self.columns} at {self.frame_rate_hz:g} Hz, {self.profile} "
            f"({self.packet_bytes}-byte packets)"
        )

    def column_azimuth_rad(self) -> np.ndarray:
        """``(columns,)`` azimuth [rad] of each destaggered column in the lidar frame (circular mean over rows)."""
        from ouster.sdk import core

        ones = np.full((self.beams, self.columns), 10_000, np.uint32)  # 10 m everywhere
        p_sensor = core.destagger(self.info, self.xyz_lut()(ones))
        R, t = self.T_lidar_sensor[:3, :3], self.T_lidar_sensor[:3, 3]
        p = p_sensor @ R.T + t
        return np.angle(np.exp(1j * np.arctan2(p[..., 1], p[..., 0])).mean(axis=0))

    def beam_directions_lidar(self) -> np.ndarray:
        """``(beams, columns, 3)`` unit beam directions in the lidar frame on the destaggered grid, from
        the SDK's lookup table (the beam origin's offset from the spin axis left out: directions only)."""
        from ouster.sdk import core

        far = np.full((self.beams, self.columns), 1_000_000, np.uint32)  # 1 km: the origin offset is negligible
        p = core.destagger(self.info, self.xyz_lut()(far)) @ self.T_lidar_sensor[:3, :3].T
        return p / np.linalg.norm(p, axis=-1, keepdims=True)


@dataclass(frozen=True)
class XyzLut:
    """The SDK's ``XYZLut`` (sensor frame, no extrinsics) as what it is, an affine map per pixel:
    ``xyz = direction * range + offset`` [m] for a return (range [mm] > 0), ``0 0 0`` for none. Read off
    the SDK's own table once (two constant range images; exact to 1e-13 m), so that a subset of pixels (an
    azimuth window) is projected without the whole image. ``direction`` and ``offset`` are
    ``(beams * columns, 3)``, flat over the staggered image."""

    direction: np.ndarray
    offset: np.ndarray
    shape: tuple[int, int]

    @staticmethod
    def of(meta: SensorMeta) -> XyzLut:
        from ouster.sdk import core

        lut = core.XYZLut(meta.info, use_extrinsics=False)
        h, w = meta.beams, meta.columns
        near, far = 1_000, 101_000  # [mm]
        a = lut(np.full((h, w), near, np.uint32)).reshape(-1, 3)
        b = lut(np.full((h, w), far, np.uint32)).reshape(-1, 3)
        direction = (b - a) / (far - near)
        return XyzLut(direction, a - direction * near, (h, w))

    def points(self, flat_index: np.ndarray, range_mm: np.ndarray) -> np.ndarray:
        """``(n, 3)`` [m] of the staggered pixels ``flat_index`` with ranges ``range_mm`` (0: ``0 0 0``)."""
        r = np.asarray(range_mm, np.float64)[:, None]
        xyz = self.direction[flat_index] * r + self.offset[flat_index]
        xyz[r[:, 0] == 0] = 0.0
        return xyz

    def __call__(self, range_mm: np.ndarray) -> np.ndarray:
        """As the SDK's: a staggered ``(h, w)`` range image [mm] -> ``(h, w, 3)`` [m]."""
        flat = np.asarray(range_mm).reshape(-1)
        return self.points(np.arange(flat.size), flat).reshape(*self.shape, 3)


def load_meta(path: str | Path) -> SensorMeta:
    """Read and check a metadata file; :class:`OusterMetaError` naming it and the problem otherwise."""
    from ouster.sdk import core

    try:
        raw = read_regular_file(path, MAX_META_BYTES, "sensor metadata")
    except InputFileError as exc:
        raise OusterMetaError(str(path), exc.problem) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise OusterMetaError(str(path), "is not UTF-8 text (not a metadata JSON file)") from None
    try:
        info = core.SensorInfo(text)
    except Exception as exc:  # the SDK raises RuntimeError/ValueError with its parser's message
        detail = " ".join(str(exc).split())[:160] or type(exc).__name__
        raise OusterMetaError(str(path), f"is not Ouster sensor metadata ({detail})") from None
    return meta_from_info(info, str(path))


def meta_from_info(info: Any, source: str) -> SensorMeta:
    """A :class:`SensorMeta` of the SDK's ``SensorInfo``, checked (sizes, angles, transform)."""
    from ouster.sdk import core

    fmt = info.format
    beams, columns = int(fmt.pixels_per_column), int(fmt.columns_per_frame)
    if beams < 1 or columns < 1:
        raise OusterMetaError(source, f"declares a {beams} x {columns} image")
    fps = float(fmt.fps or 0)
    if not fps > 0:
        raise OusterMetaError(source, "declares no frame rate (its lidar_mode is missing)")
    alt = np.asarray(info.beam_altitude_angles, float)
    az = np.asarray(info.beam_azimuth_angles, float)
    if alt.shape != (beams,) or az.shape != (beams,):
        problem = f"has {alt.size} beam altitude and {az.size} azimuth angles for its {beams} beams"
        raise OusterMetaError(source, problem)
    if not (np.isfinite(alt).all() and np.isfinite(az).all() and np.abs(alt).max() <= 90.0):
        raise OusterMetaError(source, "has beam angles that are not finite angles within +-90 deg")
    T = np.array(info.lidar_to_sensor_transform, float)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise OusterMetaError(source, "has a lidar_to_sensor_transform that is not a finite 4x4 matrix")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise OusterMetaError(source, "has a lidar_to_sensor_transform that is not a rotation and translation")
    T[:3, 3] *= 1e-3  # the metadata's translation is in millimetres
    shift = tuple(int(s) for s in fmt.pixel_shift_by_row)
    if len(shift) != beams:
        raise OusterMetaError(source, f"has {len(shift)} pixel shifts for its {beams} beams")
    pf = core.PacketFormat(info)
    window = tuple(int(c) for c in fmt.column_window)
    return SensorMeta(
        source=source,
        info=info,
        beams=beams,
        columns=columns,
        frame_rate_hz=fps,
        profile=str(fmt.udp_profile_lidar).split(".")[-1],
        lidar_mode=str(info.config.lidar_mode),
        packet_bytes=int(pf.lidar_packet_size),
        columns_per_packet=int(pf.columns_per_packet),
        column_window=(window[0], window[1]),
        pixel_shift=shift,
        beam_altitude_deg=alt,
        beam_azimuth_deg=az,
        T_sensor_lidar=T,
        serial=str(info.sn or ""),
        init_id=int(info.init_id or 0),
        firmware=str(info.fw_rev or ""),
    )


PROFILES = ("LEGACY", "RNG19_RFL8_SIG16_NIR16", "RNG19_RFL8_SIG16_NIR16_DUAL", "RNG15_RFL8_NIR8", "FIVE_WORD_PIXEL")
OS_BEAMS = (16, 32, 64, 128)


def layouts_of_size(meta: SensorMeta, packet_bytes: int) -> list[str]:
    """The beam counts and UDP profiles whose lidar packets are ``packet_bytes`` long (the metadata's
    columns per packet), e.g. ``["64-beam LEGACY"]``: what a packet of another size says about its sensor."""
    from ouster.sdk import core

    info = core.SensorInfo(meta.info.to_json_string())
    out = []
    for profile in PROFILES:
        for beams in OS_BEAMS:
            fmt = info.format
            fmt.udp_profile_lidar = getattr(core.UDPProfileLidar, profile)
            fmt.pixels_per_column = beams
            info.format = fmt
            if core.PacketFormat(info).lidar_packet_size == packet_bytes:
                out.append(f"{beams}-beam {profile}")
    return out
