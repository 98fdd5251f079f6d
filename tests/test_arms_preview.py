"""The preview's status line and legend: what was found and what became of the plan, on any arm."""

from __future__ import annotations

import html

import numpy as np
import pytest

import robots
from mooring.preview import PreviewConfig, PreviewScene, render_html
from mooring.preview.legend import legend_entries, status_line
from robots.cell import load_cell
from tests.test_preview_fixtures import failed_detection, load_scan, reference_detection, smooth_trajectory


@pytest.fixture(scope="module")
def scan():
    return load_scan()


def test_status_line_says_what_was_found_and_the_plans_outcome(scan, abb: robots.Robot) -> None:
    det = reference_detection(scan)
    traj = smooth_trajectory(abb, np.array([0.4, 0.25, -0.2, 0.3, -0.3, 0.5]))
    traj.phases.update({"approach": (0, 100), "descend": (100, len(traj.t))})
    cell = load_cell("default")
    line = status_line(PreviewScene(scan=scan, detection=det, robot=abb, trajectory=traj, cell=cell))
    assert line.startswith("abb_irb4600 in cell default · bollard found at p_lidar = (")
    assert f"{det.n_points} top points" in line
    assert f"plan OK: {traj.duration_s:.2f} s (approach {traj.t[99]:.2f} s, descend " in line
    refused = status_line(PreviewScene(scan=scan, detection=det, robot=abb, message="out of reach"))
    assert refused.endswith("plan REFUSED: out of reach")
    missing = status_line(PreviewScene(scan=scan, detection=failed_detection(), robot=abb))
    assert "bollard NOT found (" in missing and "plan" not in missing


def test_html_page_carries_the_status_and_a_folded_legend(scan, ur10: robots.Robot) -> None:
    scene = PreviewScene(scan=scan, detection=failed_detection(), robot=ur10, cell=load_cell("ur10"))
    page, _ = render_html(scene)
    assert 'id="preview-status"' in page and '<details id="preview-legend">' in page
    assert html.escape(status_line(scene)) in page
    for label, _ in legend_entries(PreviewConfig()):
        assert html.escape(label) in page
