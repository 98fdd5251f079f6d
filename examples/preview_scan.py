"""Preview one scan: the detection, the arm and the planned placement, live or as a page and a picture.

    python examples/preview_scan.py data/scans/point_cloud_99.pcd --png docs/preview.png
    python examples/preview_scan.py data/scans/point_cloud_99.pcd --html out/preview.html
    python examples/preview_scan.py data/scans/point_cloud_99.pcd --serve      # http://127.0.0.1:<port>/static/

The scan goes through the project's pipeline (perception, kinematics, planning); whatever it could not do
(no bollard found, no feasible plan) is shown in the preview as the operator's message.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mooring.pipeline import MooringPipeline, MooringResult  # noqa: E402
from mooring.preview import LoopbackViewer, PreviewScene, build_scene, write_html  # noqa: E402
from mooring.preview.snapshot import screenshot  # noqa: E402
from perception.io import read_pcd  # noqa: E402
from perception.scan import Scan  # noqa: E402


def preview_scene(scan: Scan, result: MooringResult, pipeline: MooringPipeline) -> PreviewScene:
    """What to show for one pipeline run: the bollard model at the detected pose, the plan or the refusal."""
    det = result.detection
    mesh = None
    if det.T_lidar_template is not None:
        model, T = pipeline.perception.model, det.T_lidar_template
        mesh = (model.vertices @ T[:3, :3].T + T[:3, 3], model.faces)
    message = f"No feasible plan: {result.plan_error}" if result.plan_error is not None else None
    return PreviewScene(
        scan=scan,
        detection=det,
        robot=pipeline.robot,
        trajectory=result.plan.trajectory if result.plan is not None else None,
        T_base_lidar=result.target.T_base_lidar if result.target is not None else None,
        bollard_mesh_lidar=mesh,
        eye_diameter_m=pipeline.config.planning.eye_diameter_m,
        cell=pipeline.cell,
        message=message,
        q_scan=result.q_scan,
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scan", type=Path, nargs="?", default=REPO / "data/scans/point_cloud_99.pcd")
    parser.add_argument("--html", type=Path, help="write the self-contained page here")
    parser.add_argument("--png", type=Path, help="render the page with headless chromium into this image")
    parser.add_argument("--serve", action="store_true", help="serve it live on 127.0.0.1 until Ctrl-C")
    args = parser.parse_args(argv)

    scan = read_pcd(args.scan)
    pipeline = MooringPipeline.from_config()
    result = pipeline.run(scan)
    scene = preview_scene(scan, result, pipeline)
    print(f"detection found={result.detection.found}  plan={'yes' if result.plan else 'no'}")

    if args.html or args.png:
        with tempfile.TemporaryDirectory() as tmp:
            html = write_html(args.html or Path(tmp) / "preview.html", scene)
            print(f"page   {html}")
            if args.png:
                print(f"image  {screenshot(html, args.png)}")
    if args.serve or not (args.html or args.png):
        with LoopbackViewer() as viewer:
            build_scene(viewer.vis, scene)
            print(f"live   {viewer.url}  (Ctrl-C to stop)", flush=True)
            viewer.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())
