"""The real sensor: Ouster lidar packets (a pcap capture or live UDP) into the project's organised ``Scan``.

Built on the vendor's SDK (``ouster-sdk``): its ``SensorInfo`` reads the metadata, its ``PacketFormat``
parses every packet, its ``XYZLut`` projects ranges and its ``destagger`` aligns the columns. What the SDK
does silently (it drops packets of another size, stops at a truncated record, overwrites a duplicated
column) is refused or marked here: the metadata is checked against the packets, the capture's structure is
checked record by record, and each frame says whether it is complete.

- :mod:`perception.ouster.meta`: the metadata file, validated (:class:`SensorMeta`).
- :mod:`perception.ouster.pcap`: a capture's structure (records, UDP datagrams by port and size).
- :mod:`perception.ouster.frames`: packets -> frames (completeness, column times, the firmware 3.x CRC)
  -> ``Scan`` (through the sensor's ``ScanTables``).
- :mod:`perception.ouster.decode`: a frame's channel fields decoded from its packets in one numpy pass at
  the SDK's layout (read off the SDK and self-checked against it).
- :mod:`perception.ouster.decode_bench`: ours against the SDK's frame building, timed.
- :mod:`perception.ouster.sources`: frames from a capture or from ``udp://HOST:PORT``.

Frames: the ``Scan`` a frame becomes is in the SDK's **sensor frame** (``XYZLut`` without extrinsics),
destaggered; :func:`perception.ouster.frames.to_lidar_frame` (or ``lidar_scan``, with the transform folded
into the tables) maps it into the project's ``lidar`` frame
(the dataset's, Ouster's own "lidar frame": ``p_lidar = T_lidar_sensor p_sensor`` with the metadata's
``lidar_to_sensor_transform``). See ``docs/sensor.md``.
"""

from perception.ouster.errors import OusterError, OusterMetaError, OusterPacketError, SensorSilent

__all__ = ["OusterError", "OusterMetaError", "OusterPacketError", "SensorSilent"]
