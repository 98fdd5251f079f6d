"""One object that holds what the per-frame path needs: the configuration, the bollard model, the templates.

    bp = BollardPerception.from_config("config/lab.toml", calibration="data/templates/calibration_99.npz")
    det = bp.detect(scan, method="mfcm")   # or "3dfm"

Building it loads the CAD mesh and prepares the templates' lookup tables (a fraction of a second);
``detect`` is then a pure function of the scan.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perception._kernels import warm_up
from perception.config import PerceptionConfig
from perception.detect import PreparedTemplate, detect
from perception.errors import TemplateError
from perception.model import BollardModel, load_bollard_model
from perception.occupants import OccupantModel, find_occupants, occupant_space
from perception.scan import Scan
from perception.template import cad_template, calibration_template, load_template
from perception.types import Detection, Template

METHODS = ("mfcm", "3dfm")
_AGAIN = 2  # detections again without the eye's space under the head, when rope is found (each about the last pose)
_AGAIN_SETTLED_M = 0.002  # ... until the reported point moves less than this [m]
_AGAIN_MAX_MOVE_M = 0.05  # a result farther than this from the last [m] is another object: the last is kept


@dataclass
class BollardPerception:
    config: PerceptionConfig
    model: BollardModel
    cad: PreparedTemplate
    calibration: PreparedTemplate | None = None
    occupant_model: OccupantModel | None = None

    @staticmethod
    def from_config(
        config: PerceptionConfig | str | Path | None = None, calibration: Template | Scan | str | Path | None = None
    ) -> BollardPerception:
        """Build from a config (object, TOML path or None for the defaults) and an MFCM calibration.

        ``calibration`` is a template file (``.npz``), a calibration scan (``.pcd`` path or a ``Scan``,
        from which the template is extracted with 3DFM), a ``Template``, or None (3DFM only).
        """
        if not isinstance(config, PerceptionConfig):
            config = PerceptionConfig() if config is None else PerceptionConfig.from_toml(config)
        warm_up()
        model = load_bollard_model(config.bollard)
        rim = config.accept.rim_radius_fraction
        cad = PreparedTemplate(cad_template(model, config), config.icp.coarse_template_voxel_m, rim_radius_fraction=rim)
        bp = BollardPerception(config=config, model=model, cad=cad, occupant_model=OccupantModel(model))
        if calibration is not None:
            bp.calibration = PreparedTemplate(
                bp._calibration_template(calibration),
                config.icp.coarse_template_voxel_m,
                coarse_from=cad,
                rim_radius_fraction=rim,
            )
        return bp

    def _calibration_template(self, calibration: Template | Scan | str | Path) -> Template:
        if isinstance(calibration, Template):
            return calibration
        if isinstance(calibration, Scan):
            return calibration_template(calibration, self.cad, self.config)
        path = Path(calibration)
        if path.suffix == ".npz":
            tpl = load_template(path)
            if abs(tpl.scale - self.model.scale) > 1e-6:
                raise TemplateError(
                    f"template {path} was made at bollard scale {tpl.scale}, "
                    f"but the configuration says {self.model.scale}"
                )
            return tpl
        from perception.io import read_pcd

        return calibration_template(read_pcd(path), self.cad, self.config)

    def with_pixel_shift(self, pixel_shift: tuple[int, ...]) -> BollardPerception:
        """This perception for images of another stagger (``(0,)``: already destaggered, as the Ouster
        frames of :mod:`perception.ouster` and ouster-ros clouds are); the templates are shared."""
        sensor = dataclasses.replace(self.config.sensor, pixel_shift=tuple(pixel_shift))
        return dataclasses.replace(self, config=dataclasses.replace(self.config, sensor=sensor))

    def detect(self, scan: Scan, method: str = "mfcm") -> Detection:
        """Detect the bollard in ``scan`` with MFCM (the calibration template) or 3DFM (the CAD template);
        a found bollard's occupants (rope already on it, :mod:`perception.occupants`) are in the result."""
        if method == "3dfm":
            template = self.cad
        elif method == "mfcm":
            if self.calibration is None:
                raise TemplateError("MFCM needs a calibration template; none was given")
            template = self.calibration
        else:
            raise ValueError(f"unknown method {method!r}; choose one of {METHODS}")
        det = detect(scan, template, self.config, method=method)
        if not det.found or det.T_lidar_template is None:
            return det
        t0 = time.perf_counter()
        om = self.occupant_model if self.occupant_model is not None else OccupantModel(self.model)
        occupants = find_occupants(det, om, self.config)
        timing = {**det.timing_ms, "occupants": 1e3 * (time.perf_counter() - t0)}
        for _ in range(_AGAIN if occupants.occupied else 0):
            # Rope on the bollard: again without the returns where an eye lies under the head (not all of
            # them thin, they pull the registration) nor along the eyes' loops, about the latest pose; kept if
            # still found there.
            assert occupants.T_lidar_bollard is not None and det.p_lidar is not None
            again = detect(scan, template, self.config, method, occupant_space(occupants, om, self.config))
            if not again.found or again.T_lidar_template is None or again.p_lidar is None:
                break
            moved_m = float(np.linalg.norm(again.p_lidar - det.p_lidar))
            if moved_m > _AGAIN_MAX_MOVE_M:  # another object, not the rope's pull
                break
            t1 = time.perf_counter()
            det, occupants = again, find_occupants(again, om, self.config, occupants)
            timing["again"] = timing.get("again", 0.0) + sum(again.timing_ms.values())
            timing["occupants"] += 1e3 * (time.perf_counter() - t1)
            if moved_m < _AGAIN_SETTLED_M:
                break
        return dataclasses.replace(det, occupants=occupants, timing_ms=timing)
