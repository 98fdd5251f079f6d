"""The most work any valid site configuration can ask for: one detection and one plan of a bundled scan
with every work-setting value at its declared cap (iterations, hypotheses, point counts, IK seeds) and the
slowest line limits and shortest controller period allowed. Prints the time [s] and the peak memory [MB].

    python scripts/config_worst_case.py [SCAN]
"""

from __future__ import annotations

import dataclasses
import resource
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from configkit.schema import spec_of  # noqa: E402
from mooring.config import SiteConfig, load_config  # noqa: E402
from mooring.pipeline import MooringPipeline  # noqa: E402
from perception.io import read_pcd  # noqa: E402
from perception.pipeline import BollardPerception  # noqa: E402

# Settings whose cap (le/lt) means most work, and those whose floor (ge/gt) does.
AT_CAP = {
    "support": {"ransac_iterations", "max_points"},
    "segment": {"max_candidates"},
    "icp": {"yaw_hypotheses", "refine_hypotheses", "coarse_iterations", "coarse_source_points"}
    | {"fine_iterations", "calibration_iterations", "max_source_points", "shape_iterations", "refine_margin"},
    "ik": {"n_random_seeds", "max_iterations", "stall_iterations"},
    "line": {"ik_max_iterations", "max_slowdowns"},
    "planning": {"release_dwell_s"},
}
AT_FLOOR = {"icp": {"convergence_m"}, "line": {"v_mps", "a_mps2", "j_mps3", "ik_stride"}, "planning": {"dt_s"}}


def _extreme(obj: Any, table: str) -> Any:
    """``obj`` with its work settings at their declared extremes."""
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        spec, kind = spec_of(f), type(getattr(obj, f.name))
        if f.name in AT_CAP.get(table, ()):
            changes[f.name] = kind(spec.le if spec.le is not None else spec.lt - 1)
        elif f.name in AT_FLOOR.get(table, ()):
            floor = spec.ge if spec.ge is not None else spec.gt
            changes[f.name] = kind(floor if spec.ge is not None or kind is int else floor * 1.000001)
            if changes[f.name] == 0 and kind is float:
                changes[f.name] = 1e-12
    return dataclasses.replace(obj, **changes)


def worst_case(site: SiteConfig) -> SiteConfig:
    p, pl = site.perception, site.planning
    perception = dataclasses.replace(
        p, support=_extreme(p.support, "support"), segment=_extreme(p.segment, "segment"), icp=_extreme(p.icp, "icp")
    )
    planning = dataclasses.replace(_extreme(pl, "planning"), line=_extreme(pl.line, "line"))
    return dataclasses.replace(site, perception=perception, planning=planning, ik=_extreme(site.ik, "ik"))


def main() -> None:
    scan_path = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("data/scans/point_cloud_54.pcd")
    site = load_config()
    cfg = worst_case(site)
    base = MooringPipeline.from_config(None)
    template = cfg.app.path(cfg.app.calibration_template) if cfg.app.calibration_template else None
    pipeline = MooringPipeline(cfg, BollardPerception.from_config(cfg.perception, template), base.robot, base.cell)
    scan = read_pcd(scan_path)
    pipeline.perceive(scan, cfg.app.method)  # numba's kernels load on first use
    t0 = time.perf_counter()
    result = pipeline.run(scan)
    elapsed = time.perf_counter() - t0
    n = len(result.plan.trajectory.t) if result.plan else 0
    outcome = "plan OK" if result.plan else f"refused: {result.plan_error}"
    print(
        f"worst-case configuration on {scan_path}: {elapsed:.1f} s (perceive {result.timing_ms['perceive']:.0f} ms), "
        f"{outcome}, {n} samples at {1e3 * cfg.planning.dt_s:.0f} ms; "
        f"peak memory {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024} MB"
    )


if __name__ == "__main__":
    main()
