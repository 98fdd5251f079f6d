"""perception.stages: every stage of a detection is timed (the lazy support planes too), and the
detector's functions are put back afterwards."""

from __future__ import annotations

from pathlib import Path

from perception import detect
from perception.io import read_pcd
from perception.pipeline import BollardPerception
from perception.stages import STAGES, stage_timers


def test_every_stage_is_timed_and_put_back() -> None:
    bp = BollardPerception.from_config(None)
    scan = read_pcd(Path(__file__).resolve().parents[1] / "data/scans/point_cloud_54.pcd")
    before = {name: getattr(detect, name) for name in STAGES}
    with stage_timers() as stats:
        det = bp.detect(scan, "3dfm")
    assert det.found
    for name in ("region_of_interest", "denoise", "iter_support_planes", "without_thin", "register", "_evaluate"):
        calls, seconds, _ = stats[name]
        assert calls >= 1 and seconds > 0.0, name
    assert any(key.startswith("  ICP align") for key in stats)
    assert all(getattr(detect, name) is fn for name, fn in before.items())
