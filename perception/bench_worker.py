"""The other side of ``perception.bench --against``: one detector of one source tree, driven over a pipe.

This file is not imported by the benchmark: its text is run as ``python -c`` with the tree to measure
first on ``PYTHONPATH`` and as the working folder, so the same driver measures today's code and an old
commit's (it uses only the API every release has had: ``read_pcd``, ``PerceptionConfig()``,
``BollardPerception.from_config(config, calibration=...)`` and ``.detect(scan, method)``). It reads one
JSON request per line on stdin and answers one JSON line on stdout:

- ``{"cmd": "frames", "scan": PATH, "method": M, "n": N, "seed": S}``: ``N`` detections of the scan (read
  once and kept; each frame on a fresh ``Scan`` wrapper), wall and CPU time of each [ms], found or not;
- ``{"cmd": "answer", "scan": PATH, "method": M, "seed": S}``: one detection's ``found``, ``p_lidar`` [m]
  and ``reason``;
- ``{"cmd": "quit"}``.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any


def main() -> None:  # pragma: no cover - run in a subprocess by perception.bench
    from perception.config import PerceptionConfig
    from perception.io import read_pcd
    from perception.pipeline import BollardPerception
    from perception.scan import Scan

    calibration = Path(sys.argv[1])
    detectors: dict[int, Any] = {}
    scans: dict[str, Any] = {}

    def detector(seed: int) -> Any:
        if seed not in detectors:
            config = PerceptionConfig()
            config = dataclasses.replace(config, bollard=dataclasses.replace(config.bollard, seed=seed))
            detectors[seed] = BollardPerception.from_config(config, calibration=calibration)
        return detectors[seed]

    def fresh(path: str) -> Any:
        if path not in scans:
            scans[path] = read_pcd(path)
        s = scans[path]
        return Scan(points=s.points, width=s.width, height=s.height, order=s.order, source=s.source)

    for line in sys.stdin:
        req = json.loads(line)
        if req["cmd"] == "quit":
            break
        bp = detector(int(req["seed"]))
        if req["cmd"] == "frames":
            wall, cpu, found = [], [], []
            for _ in range(int(req["n"])):
                scan = fresh(req["scan"])
                t, c = time.perf_counter(), time.process_time()
                det = bp.detect(scan, req["method"])
                wall.append(1e3 * (time.perf_counter() - t))
                cpu.append(1e3 * (time.process_time() - c))
                found.append(bool(det.found))
            out: dict[str, Any] = {"wall_ms": wall, "cpu_ms": cpu, "found": found}
        else:
            det = bp.detect(fresh(req["scan"]), req["method"])
            p = None if not det.found or det.p_lidar is None else [float(v) for v in det.p_lidar]
            out = {"found": bool(det.found), "p_lidar": p, "reason": det.reason}
        sys.stdout.write(json.dumps(out) + "\n")
        sys.stdout.flush()


if __name__ == "__main__":  # pragma: no cover
    main()
