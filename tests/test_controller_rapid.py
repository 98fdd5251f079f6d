"""RAPID export: knot decimation, the module ``mooring.plan --rapid`` writes, and that module read back."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from controller.config import ControllerConfig
from controller.errors import RapidExportError
from controller.knots import decimate, polyline_deviation
from controller.rapid import ToolFrame, write_program
from controller.rapid_read import RapidParseError, compare, parse_module
from mooring.plan import main

ROOT = Path(__file__).resolve().parents[1]
SCAN = ROOT / "data" / "scans" / "point_cloud_54.pcd"


def wavy(n: int = 1250, dt: float = 0.004) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) * dt
    return t, np.stack([20 * np.sin(0.4 * (k + 1) * t) for k in range(6)], axis=1)  # [deg], <= 115 deg/s^2


def dense_distance(q_deg: np.ndarray, knots_deg: np.ndarray, per_segment: int = 400) -> np.ndarray:
    """Each sample's distance to the knot polyline, by brute force over densely sampled segments."""
    s = np.linspace(0.0, 1.0, per_segment)[:, None, None]
    pts = (knots_deg[:-1][None] + s * (knots_deg[1:] - knots_deg[:-1])[None]).reshape(-1, q_deg.shape[1])
    return np.array([np.linalg.norm(pts - q, axis=1).min() for q in q_deg])


@pytest.mark.parametrize("bound", [0.5, 0.2, 0.05])
def test_decimation_holds_the_bound_and_the_minimum_segment(bound: float) -> None:
    t, q = wavy()
    knots = decimate(q, bound, 10, forced=[400])
    assert knots[0] == 0 and knots[-1] == len(q) - 1 and 400 in knots
    assert np.diff(knots).min() >= 10
    assert polyline_deviation(q, knots, timed=True).max() <= bound
    assert dense_distance(q[::5], q[knots]).max() <= bound + 1e-3  # the path bound, independently
    # not trivially dense: fewer knots for a looser bound, far fewer than samples
    assert len(knots) < len(q) / 5


def test_a_looser_bound_needs_fewer_knots() -> None:
    _, q = wavy()
    assert len(decimate(q, 0.5, 10)) < len(decimate(q, 0.15, 10)) < len(decimate(q, 0.05, 10))


def test_a_bend_sharper_than_the_minimum_segment_allows_is_refused() -> None:
    _, q = wavy()
    with pytest.raises(RapidExportError, match="minimum segment"):
        decimate(q * 50, 0.01, 50)


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, str, dict]:
    out = tmp_path_factory.mktemp("rapid")
    code = main([str(SCAN), "--rapid", str(out / "plan.mod"), "--json", str(out / "plan.json"), "-q"])
    return code, (out / "plan.mod").read_text(), json.loads((out / "plan.json").read_text())


def test_the_module_parses_back_to_the_plan(exported: tuple[int, str, dict], abb) -> None:
    code, text, doc = exported
    assert code == 0
    module = parse_module(text)
    t = np.array(doc["plan"]["t"])
    q = np.degrees(np.array(doc["plan"]["q"]))
    lim = abb.limits
    fig = compare(module, t, q, np.degrees(lim.v_max), np.degrees(lim.q_min), np.degrees(lim.q_max))
    assert fig.start_error_deg <= 0.01 and fig.end_error_deg <= 0.01  # ends within 0.01 deg
    assert abs(fig.duration_s - fig.plan_duration_s) <= 0.02 * fig.plan_duration_s  # times within 2 %
    assert fig.max_knot_time_error_s <= 0.02 * fig.plan_duration_s
    assert fig.max_path_deviation_deg <= 0.5 and fig.max_timed_deviation_deg <= 0.5  # path within 0.5 deg
    assert fig.max_speed_ratio <= 1.0 and fig.max_limit_excess_deg < 0.0  # within the IRB 4600's limits
    knots = np.array([mv.joints_deg for mv in module.moves])
    assert dense_distance(q[::3], knots).max() <= 0.5
    # each knot move's time is the plan's time between the samples it joins
    times = np.cumsum([mv.time_s for mv in module.moves[1:]])
    for mv, tk in zip(module.moves[1:], times):
        i = int(round(tk / doc["plan"]["dt_s"]))
        assert np.abs(q[i] - mv.joints_deg).max() <= 0.01
    assert 5 < len(module.moves) < len(t) / 10  # decimated, not 4 ms dense


def test_the_module_has_the_controller_s_form(exported: tuple[int, str, dict]) -> None:
    _, text, _ = exported
    module = parse_module(text)
    cfg = ControllerConfig()
    assert module.name == cfg.module_name
    first, *rest = module.moves
    assert first.time_s is None and first.zone == "fine" and first.speed == cfg.rapid_start_speed
    assert all(mv.time_s is not None and mv.time_s >= cfg.rapid_min_segment_s - 1e-9 for mv in rest)
    assert [mv.zone for mv in rest[:-1]] == [cfg.rapid_zone] * (len(rest) - 1) and rest[-1].zone == "fine"
    assert all(mv.external == (9e9,) * 6 and mv.tool == cfg.tool_name for mv in module.moves)
    # tooldata: the gripper's TCP from robots/abb_irb4600/config.toml (0.65 m along tool z) and the load
    robhold, (xyz, quat), (mass, cog, aom, ix, iy, iz) = module.tool
    assert robhold is True and xyz == [0, 0, 650] and quat == [1, 0, 0, 0]
    assert mass == cfg.tool_mass_kg and cog == [1e3 * v for v in cfg.tool_cog_m] and aom == [1, 0, 0, 0]
    assert [ix, iy, iz] == list(cfg.tool_inertia_kgm2)
    assert any("mooring-stack" in c and "--rapid" in c for c in module.comments)
    assert any("point_cloud_54.pcd" in c and "sha256" in c for c in module.comments)
    assert text.startswith("MODULE ") and text.rstrip().endswith("ENDMODULE") and "PROC main()" in text


def test_rapid_read_prints_the_parse_back_figures(
    exported: tuple[int, str, dict], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from controller import rapid_read

    _, text, doc = exported
    (tmp_path / "m.mod").write_text(text)
    (tmp_path / "p.json").write_text(json.dumps(doc))
    assert rapid_read.main([str(tmp_path / "m.mod"), "--plan", str(tmp_path / "p.json")]) == 0
    out = capsys.readouterr().out
    assert "ends" in out and "(0.00 %)" in out and "within 0.4" in out and "inside the position limits" in out
    (tmp_path / "m.mod").write_text(text.replace("ENDMODULE", ""))
    assert rapid_read.main([str(tmp_path / "m.mod"), "--plan", str(tmp_path / "p.json")]) == 2


def test_the_output_is_reproducible() -> None:
    t, q = wavy(500)
    tool = ToolFrame((0.0, 0.0, 0.65), (1.0, 0.0, 0.0, 0.0))
    qd = np.gradient(np.radians(q), 0.004, axis=0)
    a = write_program(t, np.radians(q), qd, 0.004, tool, ControllerConfig(), ["made by a test"])
    b = write_program(t, np.radians(q), qd, 0.004, tool, ControllerConfig(), ["made by a test"])
    assert a.text == b.text


@pytest.mark.parametrize(
    "text",
    [
        "MODULE M\nENDMODULE\n",  # no tool, no main
        "PROC main()\nENDPROC\n",  # no module
        "MODULE M\n    PERS tooldata t := [TRUE,[[0,0,0],[1,0,0,0]],[1,[0,0,0],[1,0,0,0],0,0,0]];\n    PROC main()\n"
        "        MoveJ p10, v100, fine, t;\n    ENDPROC\nENDMODULE\n",  # an instruction the writer never makes
        "MODULE M\n    PERS tooldata t := [TRUE,[[0,0,0],[1,0,0,0]],[1,[0,0,0],[1,0,0,0],0,0,0]];\n    PROC main()\n"
        "        MoveAbsJ [[1,2,3],[9E9,9E9,9E9,9E9,9E9,9E9]], v100, fine, t;\n    ENDPROC\nENDMODULE\n",
    ],
)
def test_the_reader_refuses_what_the_writer_does_not_make(text: str) -> None:
    with pytest.raises(RapidParseError):
        parse_module(text)


def test_the_controller_side_module_matches_the_sensor_s_settings(exported: tuple[int, str, dict]) -> None:
    """MooringEGM.mod (the controller's side) agrees with ControllerConfig, the simulator and the export."""
    from controller.sim import SimConfig

    text = (ROOT / "controller" / "robotware" / "MooringEGM.mod").read_text()
    const = dict(re.findall(r"CONST num (\w+) := ([-\d.]+);", text))
    cfg = ControllerConfig()
    assert float(const["sample_rate"]) == 1e3 * cfg.cycle_s
    assert float(const["comm_timeout"]) == SimConfig(sensor=("127.0.0.1", 1), start_deg=(0.0,) * 6).comm_timeout_s
    assert float(const["cond_time"]) > 60.0  # longer than any plan
    assert float(const["max_speed_dev"]) > np.degrees(3.0)  # above the fastest joint of the arm's config
    for instruction in ("EGMSetupUC ROB_1", "\\Joint \\CommTimeout", "EGMActJoint", "EGMRunJoint", "EGMStop"):
        assert instruction in text
    assert '"EGMsensor"' in text and "UDPUC" in text and "ERR_UDPUC_COMM" in text
    tool = re.search(r"PERS tooldata tRopeGripper := (\[.*\]);", text)
    assert tool is not None and f"PERS tooldata {cfg.tool_name} := {tool[1]};" in exported[1]
    assert text.startswith("MODULE MooringEGM") and text.rstrip().endswith("ENDMODULE")


def test_a_refused_export_leaves_the_old_module_and_no_partial_file(tmp_path: Path, monkeypatch) -> None:
    """--rapid goes through the checked output file: written whole by rename, or not at all."""
    import controller.rapid  # mooring.controller_link imports the writer from it when --rapid is given

    target = tmp_path / "plan.mod"
    target.write_text("MODULE Old\nENDMODULE\n")

    def refuse(*args: object, **kwargs: object) -> None:
        raise RapidExportError("a bend sharper than the minimum segment allows (test)")

    monkeypatch.setattr(controller.rapid, "write_program", refuse)
    code = main([str(SCAN), "--rapid", str(target), "-q"])
    assert code == 4  # ExitCode.NO_PLAN: no program within the bounds
    assert target.read_text() == "MODULE Old\nENDMODULE\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.mod"]  # no temporary file left beside it


def test_an_unwritable_rapid_path_is_refused_before_any_work(tmp_path: Path, capsys) -> None:
    code = main([str(SCAN), "--rapid", str(tmp_path), "-q"])
    assert code == 2
    assert "--rapid" in capsys.readouterr().err
