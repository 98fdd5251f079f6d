"""Make the MFCM template from a calibration scan, and estimate the bollard's scale from it.

    python -m perception.calibrate data/scans/point_cloud_99.pcd --out data/templates/calibration_99.npz
    python -m perception.calibrate data/scans/point_cloud_99.pcd --estimate-scale

The scale is the one number the CAD model cannot give: the replica in the lab is about 0.62x its CAD.
It is estimated as the scale at which 3DFM's point-to-plane RMSE on the calibration scan is smallest
(a parabola through the grid's best three points).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

from clikit.outputs import OutputError, OutputFile
from configkit import ConfigError
from perception.config import PerceptionConfig
from perception.detect import PreparedTemplate, detect
from perception.errors import PerceptionError, TemplateError
from perception.model import load_bollard_model
from perception.scan import Scan
from perception.template import cad_template, calibration_template, template_bytes


def scale_profile(scan: Scan, config: PerceptionConfig, scales: np.ndarray) -> np.ndarray:
    """3DFM's fit RMSE [m] on ``scan`` at each bollard scale (inf where the bollard is not found)."""
    rmse = np.full(len(scales), np.inf)
    for i, s in enumerate(scales):
        cfg = config.replace(bollard=dataclasses.replace(config.bollard, scale=float(s)))
        model = load_bollard_model(cfg.bollard)
        det = detect(scan, PreparedTemplate(cad_template(model, cfg), cfg.icp.coarse_template_voxel_m), cfg)
        if det.found:
            rmse[i] = det.rmse_m
    return rmse


def estimate_scale(scan: Scan, config: PerceptionConfig, scales: np.ndarray | None = None) -> float:
    """The bollard scale that fits the calibration scan best (see the module's doc)."""
    scales = np.linspace(0.54, 0.76, 12) if scales is None else np.asarray(scales, float)
    rmse = scale_profile(scan, config, scales)
    if not np.isfinite(rmse).any():
        raise ValueError(
            f"the bollard is not found in {scan.source} at any scale in {scales.min():.2f}-{scales.max():.2f}"
        )
    k = int(np.argmin(rmse))
    if 0 < k < len(scales) - 1 and np.isfinite(rmse[k - 1 : k + 2]).all():
        a, b, _ = np.polyfit(scales[k - 1 : k + 2], rmse[k - 1 : k + 2], 2)
        if a > 0:
            return float(np.clip(-b / (2 * a), scales[k - 1], scales[k + 1]))
    return float(scales[k])


def main(argv: list[str] | None = None) -> int:
    from perception.io import read_pcd

    ap = argparse.ArgumentParser(prog="python -m perception.calibrate", description=__doc__.splitlines()[0])
    ap.add_argument("scan", type=Path, help="the calibration scan (lidar straight above the bollard)")
    ap.add_argument("--config", type=Path, help="perception TOML (defaults otherwise)")
    ap.add_argument("--out", type=Path, help="write the MFCM template here (.npz)")
    ap.add_argument("--estimate-scale", action="store_true", help="estimate the bollard's scale and print it")
    args = ap.parse_args(argv)
    out: OutputFile | None = None
    try:  # the configuration, the output path and the scan, before any work
        config = PerceptionConfig.from_toml(args.config) if args.config else PerceptionConfig()
        out = OutputFile("--out", args.out) if args.out else None
        scan = read_pcd(args.scan)
    except (ConfigError, OutputError, PerceptionError) as exc:  # PerceptionError: the scan (InputFileError)
        if out is not None:
            out.discard()
        print(f"error: {str(exc).rstrip('.')}.", file=sys.stderr)
        return 2
    if args.estimate_scale:
        s = estimate_scale(scan, config)
        print(f"estimated bollard scale: {s:.3f} (configured: {config.bollard.scale:.3f})")
    if out is not None:
        try:
            model = load_bollard_model(config.bollard)
            cad = PreparedTemplate(cad_template(model, config), config.icp.coarse_template_voxel_m)
            tpl = calibration_template(scan, cad, config)
            out.commit(template_bytes(tpl))
        except (OutputError, PerceptionError) as exc:  # no bollard to take the template from; a full disk
            out.discard()
            print(f"error: {str(exc).rstrip('.')}.", file=sys.stderr)
            return 3 if isinstance(exc, TemplateError) else 2
        visible = np.array(tpl.meta["visible_top_centroid_m"])
        print(
            f"wrote {args.out}: {len(tpl.points)} points, {int(tpl.top_mask.sum())} on the top; reported point "
            f"{np.round(tpl.centroid, 4).tolist()} m (bollard frame), the top points' own centroid "
            f"{1e3 * np.linalg.norm(visible - tpl.centroid):.1f} mm from it"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
