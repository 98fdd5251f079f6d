"""Templates: the CAD head (3DFM, Algorithm 1 steps 1-3) and the calibration scan's head (MFCM, Algorithm 2).

Both live in the ``bollard`` frame of :mod:`perception.model` (metres, +y up, y = height above the
surface the bollard stands on), so a detection's pose ``T_lidar_bollard`` means the same for both.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from perception.config import PerceptionConfig
from perception.errors import TemplateError
from perception.model import BollardModel
from perception.types import Template

if TYPE_CHECKING:
    from perception.detect import PreparedTemplate
    from perception.scan import Scan

TEMPLATE_FORMAT = 1
SAMPLING_SEED = 0  # the CAD's surface sampling: a property of the model, not of a frame (``bollard.seed``
#   drives only the per-frame randomness, so two detection seeds match against the same template)
MAX_TEMPLATE_BYTES = 64 * 1024 * 1024  # cap on a template file and on its unpacked arrays [bytes]


def cad_template(model: BollardModel, config: PerceptionConfig) -> Template:
    """Sample the CAD head (top surface and sides down to the underside) as the 3DFM template.

    The top surface is cut out by the head's RANSAC top plane (:func:`perception.model.load_bollard_model`);
    its area-weighted centroid is the reported reference point. The sampling is the same whatever
    ``bollard.seed`` (:data:`SAMPLING_SEED`): the template is part of the model.
    """
    rng = np.random.default_rng(SAMPLING_SEED)
    centres = model.vertices[model.faces].mean(axis=1)
    bottom = config.bollard.template_bottom_fraction * model.height_m
    head = (centres[:, 1] >= bottom) & (model.face_normals[:, 1] > -0.3)
    pts, nrm = model.sample(config.bollard.sample_spacing_m, rng, head)
    # A sample is on the top surface when its face is: up-facing, in the upper half of the head.
    top = (nrm[:, 1] >= config.bollard.top_normal_min_cos) & (
        pts[:, 1] >= model.head_underside_m + 0.5 * (model.top_plane_height_m - model.head_underside_m)
    )
    return Template(
        points=pts,
        centroid=model.top_centroid.copy(),
        normal=np.array([0.0, 1.0, 0.0]),
        kind="cad",
        normals=nrm,
        top_mask=top,
        scale=model.scale,
        source=model.source,
        meta={
            "head_band_m": [bottom, model.height_m],
            "top_area_m2": model.top_area_m2,
            "spacing_m": config.bollard.sample_spacing_m,
            "head_radius_m": model.head_radius_m,
            "top_plane_m": model.top_plane_height_m,
            "head_underside_m": model.head_underside_m,
        },
    )


def save_template(path: str | Path, template: Template) -> Path:
    """Write a template to a small ``.npz`` file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(template_bytes(template))
    return path


def template_bytes(template: Template) -> bytes:
    """A template as the bytes of its ``.npz`` file (for an atomic writer)."""
    buffer = io.BytesIO()
    np.savez_compressed(
        buffer,
        format=TEMPLATE_FORMAT,
        points=template.points.astype(np.float32),
        normals=template.normals.astype(np.float32),
        top_mask=template.top_mask,
        centroid=template.centroid,
        normal=template.normal,
        kind=template.kind,
        scale=template.scale,
        source=template.source,
        meta=json.dumps(template.meta),
    )
    return buffer.getvalue()


def load_template(path: str | Path) -> Template:
    """Read a template written by :func:`save_template`; ``TemplateError`` if it is not one.

    Bounded like every input: a regular file of at most ``MAX_TEMPLATE_BYTES``, whose arrays unpack to
    at most that many bytes, with finite ``(N, 3)`` points and normals.
    """
    from perception.io import InputFileError, open_regular_file

    path = Path(path)
    try:
        with open_regular_file(path, "template") as fh:
            if os.fstat(fh.fileno()).st_size > MAX_TEMPLATE_BYTES:
                raise TemplateError(f"template {path} is larger than {MAX_TEMPLATE_BYTES} bytes")
            with zipfile.ZipFile(fh) as archive:
                unpacked = sum(info.file_size for info in archive.infolist())
            if unpacked > MAX_TEMPLATE_BYTES:
                raise TemplateError(f"template {path} unpacks to {unpacked} bytes, more than {MAX_TEMPLATE_BYTES}")
            fh.seek(0)
            with np.load(fh, allow_pickle=False) as z:
                if int(z["format"]) != TEMPLATE_FORMAT:
                    raise TemplateError(f"template {path} has format {int(z['format'])}, expected {TEMPLATE_FORMAT}")
                template = Template(
                    points=z["points"].astype(np.float64),
                    normals=z["normals"].astype(np.float64),
                    top_mask=z["top_mask"].astype(bool),
                    centroid=z["centroid"],
                    normal=z["normal"],
                    kind=str(z["kind"]),
                    scale=float(z["scale"]),
                    source=str(z["source"]),
                    meta=json.loads(str(z["meta"])),
                )
    except InputFileError as exc:
        raise TemplateError(str(exc).rstrip(".")) from None
    except (OSError, KeyError, ValueError, TypeError, EOFError, zipfile.BadZipFile) as exc:
        raise TemplateError(f"cannot read template {path}: {str(exc)[:120]}") from None
    points, normals, top_mask = template.points, np.asarray(template.normals), np.asarray(template.top_mask)
    centroid, normal = np.asarray(template.centroid, float), np.asarray(template.normal, float)
    n = len(points)
    shapes_ok = (
        points.shape == normals.shape == (n, 3) and top_mask.shape == (n,) and centroid.shape == normal.shape == (3,)
    )
    if n == 0 or not shapes_ok:
        raise TemplateError(f"template {path} does not hold (N, 3) points and normals with N > 0")
    if not all(np.isfinite(a).all() for a in (points, normals, centroid, normal)) or not np.isfinite(template.scale):
        raise TemplateError(f"template {path} holds NaN or infinite values")
    return template


def calibration_template(scan: Scan, cad: PreparedTemplate, config: PerceptionConfig, neighbours: int = 16) -> Template:
    """MFCM's template (Algorithm 2): the head as seen in the calibration scan, in the ``bollard`` frame.

    3DFM finds the head in the calibration scan (the lidar straight above the bollard); its inlier
    points, mapped into the bollard frame by that alignment, become the template. The sensor's range
    noise (about 1.5 cm here) is taken out of the template by projecting every point onto the plane of
    its ``neighbours`` nearest points, whose normal it keeps. The reported point is the
    CAD's head-top centroid carried into the calibration scan by that alignment (the paper reports the
    centroid of the template's own top points instead; that point, kept in ``meta`` and used for the
    paper's error, sits where the calibration scan happened to sample the top: 6 mm off the CAD's for
    scan 99, and it agreed worse with the dataset's labels when the two were compared). The extraction
    runs with :data:`SAMPLING_SEED`, not ``bollard.seed``: one calibration scan gives one template.
    """
    from scipy.spatial import cKDTree

    from perception.detect import locate

    # The template is part of the model: extracted the same way whatever the detection seed.
    det, head_l = locate(scan, cad, config.with_seed(SAMPLING_SEED), method="3dfm")
    if not det.found or det.T_lidar_template is None:
        raise TemplateError(f"no bollard found in the calibration scan {scan.source}: {det.reason}")
    T_b_l = np.linalg.inv(det.T_lidar_template)
    p = head_l @ T_b_l[:3, :3].T + T_b_l[:3, 3]
    viewpoint_b = T_b_l[:3, 3]  # the lidar's origin in the bollard frame
    _, nn = cKDTree(p).query(p, k=min(neighbours, len(p)))
    q = p[nn]
    c = q.mean(axis=1)
    cov = np.einsum("nki,nkj->nij", q - c[:, None], q - c[:, None])
    _, evecs = np.linalg.eigh(cov)
    normals = evecs[:, :, 0]
    normals *= np.sign(np.einsum("ij,ij->i", viewpoint_b - p, normals))[:, None]
    smooth = p - np.einsum("ij,ij->i", p - c, normals)[:, None] * normals
    cad_t = cad.template
    # Top surface: where the CAD template's nearest point is on the top.
    _, idx = cKDTree(cad_t.points).query(smooth)
    top = cad_t.top_mask[idx] & (normals[:, 1] >= config.bollard.top_normal_min_cos - 0.1)
    if top.sum() < config.accept.min_top_points:
        raise TemplateError(f"the calibration scan {scan.source} shows only {int(top.sum())} points of the head's top")
    meta = dict(cad_t.meta)
    meta.update(
        {
            "calibration_scan": scan.source,
            "calibration_fitness": det.fitness,
            "calibration_rmse_m": det.rmse_m,
            "visible_top_centroid_m": smooth[top].mean(axis=0).tolist(),
        }
    )
    return Template(
        points=smooth,
        centroid=cad_t.centroid.copy(),
        normal=np.array([0.0, 1.0, 0.0]),
        kind="calibration",
        normals=normals,
        top_mask=top,
        scale=cad_t.scale,
        source=scan.source,
        meta=meta,
    )
