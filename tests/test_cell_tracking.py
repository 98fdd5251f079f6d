"""The tracking error's decomposition (``python -m mooring.cell.tracking``): its parts add up to the error
the judge measures, and the loop's prediction through the arm's lag leaves the following part small."""

from __future__ import annotations

import numpy as np
import pytest

from mooring.cell.tracking import COMPONENTS, decompose, main, report
from mooring.pipeline import MooringPipeline


@pytest.fixture(scope="module")
def calm():
    return decompose(MooringPipeline.from_config(None), "calm", 1)


def test_the_parts_add_up_to_the_error_the_judge_measures(calm) -> None:
    d, j = calm
    assert j.placed and j.tracking_rms_m is not None
    tracked = np.isfinite(d.errors["prediction"]).all(axis=1)  # from the first measurement on
    assert tracked[d.phase == "descend"].all()
    e = {name: v[tracked] for name, v in d.errors.items()}
    np.testing.assert_allclose(e["total"], e["prediction"] + e["pursuit"] + e["following"], atol=1e-12)
    np.testing.assert_allclose(e["prediction"], e["nowcast"] + e["extrapolation"], atol=1e-12)
    # the same samples as the judge's, shifted by the lag: the same RMS within a millimetre
    assert d.rms_mm("total", "descend") == pytest.approx(1e3 * j.tracking_rms_m, abs=1.0)
    # the loop predicts through the lag it reads: where the arm was is where it was commanded a lag before
    assert d.rms_mm("following", "descend") < 2.0
    table = report(d)
    assert all(name in table for name in COMPONENTS) and "| descend |" in table
    # the rates the pursuit was fed against the true head's (calm: the head at 0.01 m/s, the error ~30 mm/s of noise)
    assert d.v_error_mps is not None and "rate error [mm/s]" in table
    assert np.isfinite(d.v_error_mps[d.phase == "descend"]).all()
    assert np.sqrt(np.mean(np.sum(d.v_error_mps[d.phase == "descend"] ** 2, axis=1))) < 0.05


def test_a_bad_sea_state_is_refused_in_one_line(capsys) -> None:
    assert main(["--sea-state", "hs:-1", "--seed", "0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1
