"""The closed loop's preview: a real run's log (calm sea, seed 0, through ``python -m mooring.cell --json
--html`` once) drawn into a visualizer that records its commands; bad logs; the CLIs and the live server."""

from __future__ import annotations

import copy
import json
import os
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import robots
from mooring.cell import view
from mooring.cell.__main__ import main as cell_main
from mooring.preview import PreviewConfig, paths
from mooring.preview.cellrun import LogError, check_robot, parse_log
from mooring.preview.cellscene import BOLLARD, BOLLARD_HEAD, BOLLARD_MODEL, build_cell_scene, status_line
from robots.batch_fk import frame_transforms
from robots.cell import load_cell
from tests.test_cell_cli import _write_pcd_recording, frames  # noqa: F401 (frames: the recording's fixture)
from tests.test_preview_fixtures import REPO, recording_visualizer

EXIT_WAIT_S = 30.0
pytestmark = pytest.mark.xdist_group("cell_run")  # one worker makes the session's closed-loop run for both files


@pytest.fixture(scope="module")
def run_files(cell_run_files: tuple[Path, Path]) -> tuple[Path, Path]:
    """One calm run (seed 0): its log and its page (made once per session, ``conftest.cell_run_files``)."""
    return cell_run_files


@pytest.fixture(scope="module")
def doc(run_files: tuple[Path, Path]) -> dict[str, Any]:
    return json.loads(run_files[0].read_text())


@pytest.fixture(scope="module")
def robot() -> robots.Robot:
    return robots.load("abb_irb4600")


def _clips(rec: Any) -> dict[str, dict]:
    anim = rec.last("set_animation", "")
    return {a["path"]: a["clip"] for a in anim["animations"]}


def _track(clip: dict, name: str) -> np.ndarray:
    keys = next(tr for tr in clip["tracks"] if tr["name"] == name)["keys"]
    return np.array([k["value"] for k in keys])


def _frame_times(doc: dict[str, Any], fps: float) -> np.ndarray:
    t = np.asarray(doc["t"])
    n = int(np.ceil((t[-1] - t[0]) * fps - 1e-9)) + 1
    return t[0] + np.arange(n) / fps


def _interp(t_src: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(t, t_src, np.asarray(values)[:, j]) for j in range(np.shape(values)[1])], axis=1)


def _rotate(quat_xyzw: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``v`` (3,) rotated by each quaternion (K, 4) (three.js order x, y, z, w)."""
    xyz, w = quat_xyzw[:, :3], quat_xyzw[:, 3:]
    t = 2.0 * np.cross(xyz, v)
    return v + w * t + np.cross(xyz, t)


@pytest.fixture(scope="module")
def drawn(doc: dict[str, Any], robot: robots.Robot) -> tuple[Any, Any]:
    vis, rec = recording_visualizer()
    summary = build_cell_scene(vis, parse_log(doc), robot, load_cell(), autoplay=False)
    return summary, rec


def test_the_run_wrote_its_log_with_the_robot_and_its_page(run_files, doc) -> None:
    assert doc["robot"] == "abb_irb4600" and doc["outcome"] == "placed"
    page = run_files[1].read_text()
    assert "<title>Mooring preview: closed loop, placed</title>" in page
    assert 'id="preview-status"' in page and "eye-to-axis miss at release" in page and "placed" in page
    assert 'id="preview-autoplay"' in page  # plays once on open
    assert "bollard (its CAD model) at the true pose" in page  # the CLI draws the configured bollard whole
    assert not list(run_files[1].parent.glob(".*.part")), "no temporary file is left behind"


def test_one_key_frame_per_resampled_sample(drawn, doc) -> None:
    summary, rec = drawn
    fps = PreviewConfig().animation.fps
    n = len(_frame_times(doc, fps))
    assert summary.n_animation_frames == n and n > 100
    clips = _clips(rec)
    for path in (
        "/meshcat/" + paths.EYE,
        "/meshcat/" + BOLLARD,
        "/meshcat/" + paths.QUAY,
        "/meshcat/arm/visuals/link_3_0",
    ):
        keys = next(tr for tr in clips[path]["tracks"] if tr["name"] == ".position")["keys"]
        assert [k["time"] for k in keys] == list(range(n)), path
        assert clips[path]["fps"] == fps
    assert rec.last("set_animation", "")["options"]["play"] is False


def test_the_eye_is_held_until_the_release_then_stays_on_the_head(drawn, doc, robot) -> None:
    _, rec = drawn
    fps = PreviewConfig().animation.fps
    t_f = _frame_times(doc, fps)
    p_eye = _track(_clips(rec)["/meshcat/" + paths.EYE], ".position")
    t, q = np.asarray(doc["t"]), np.asarray(doc["q"])
    T_gripper = frame_transforms(robot, _interp(t, q, t_f), robot.tool_frame) @ np.asarray(doc["T_tool0_eye"])
    t_release = t[doc["release_index"]]
    held, after = t_f < t_release, t_f >= t_release
    assert held.sum() > 10 and after.sum() > 10
    np.testing.assert_allclose(p_eye[held], T_gripper[held, :3, 3], atol=1e-9)
    # after the release the gripper retreats, the eye does not: it moves as the head top does
    assert np.linalg.norm(T_gripper[-1, :3, 3] - p_eye[-1]) > 0.2
    p_top = _interp(t, doc["bollard_true"]["p_top_base"], t_f)
    p_release = (frame_transforms(robot, q[doc["release_index"]], robot.tool_frame)[0] @ doc["T_tool0_eye"])[:3, 3]
    drift = (p_eye[after] - p_release) - (p_top[after] - _interp(t, doc["bollard_true"]["p_top_base"], [t_release]))
    assert np.abs(drift).max() < 5e-3, "relative to the head top the eye stays put (the axis tilts a little)"
    assert np.ptp(p_top[after], axis=0).max() > 5e-3, "the head moves, so the test can tell"


def test_the_bollard_node_moves_as_the_truth(drawn, doc) -> None:
    _, rec = drawn
    t_f = _frame_times(doc, PreviewConfig().animation.fps)
    clip = _clips(rec)["/meshcat/" + BOLLARD]
    truth = doc["bollard_true"]
    t = np.asarray(doc["t"])
    np.testing.assert_allclose(_track(clip, ".position"), _interp(t, truth["p_top_base"], t_f), atol=1e-9)
    up = _interp(t, truth["up_base"], t_f)
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    np.testing.assert_allclose(_rotate(_track(clip, ".quaternion"), np.array([0.0, 0.0, 1.0])), up, atol=1e-9)
    # the head itself: a cylinder of the head's radius and depth hanging below that node's origin (the top)
    head = rec.last("set_object", "/meshcat/bollard/head")["object"]["geometries"][0]
    assert head["radiusTop"] == pytest.approx(doc["head_radius_m"]) and head["height"] == pytest.approx(
        doc["head_depth_m"]
    )


@pytest.fixture(scope="module")
def model() -> Any:
    """The configured bollard's scaled CAD model (the one the run's detector used)."""
    from mooring.config import load_config
    from perception.model import load_bollard_model

    return load_bollard_model(load_config().perception.bollard)


def _mesh(rec: Any, path: str) -> np.ndarray:
    geometry = rec.last("set_object", path)["object"]["geometries"][0]
    return np.frombuffer(geometry["data"]["attributes"]["position"]["array"].data, np.float32).reshape(-1, 3)


def test_the_bollard_is_drawn_whole_from_its_cad_model(doc, robot, model) -> None:
    """Head, post and base from the scaled CAD mesh, hung below the moving node's origin (the head top on
    the axis): not a floating head."""
    vis, rec = recording_visualizer()
    summary = build_cell_scene(vis, parse_log(doc), robot, load_cell(), bollard=model, autoplay=False)
    assert BOLLARD_MODEL in summary.nodes and BOLLARD_HEAD not in summary.nodes
    v = _mesh(rec, "/meshcat/" + BOLLARD_MODEL)
    assert len(v) == len(model.vertices) and doc["head_radius_m"] == pytest.approx(model.head_radius_m)
    assert v[:, 2].max() == pytest.approx(0.0, abs=1e-5)  # the head's highest point at the node's origin
    assert v[:, 2].min() == pytest.approx(-model.height_m, abs=1e-5)  # down to the base's bottom, on the quay
    r_axis = np.linalg.norm(v[:, :2], axis=1)  # about the axis (the node's z)
    head = v[:, 2] >= -model.head_depth_m - 1e-5
    assert r_axis[head].max() == pytest.approx(model.head_radius_m, abs=1e-5)  # the head about the eye's axis
    faces = np.asarray(model.faces)
    z_lo, z_hi = v[faces, 2].min(axis=1), v[faces, 2].max(axis=1)
    levels = np.linspace(-model.height_m, 0.0, 200)
    assert all(((z_lo <= z) & (z_hi >= z)).any() for z in levels)  # no gap from the base to the top
    z_post = -0.5 * (model.head_depth_m + model.height_m)  # halfway down the post, below the head
    a, b = v[faces].reshape(-1, 3), v[np.roll(faces, 1, axis=1)].reshape(-1, 3)  # every face's edges
    cuts = (a[:, 2] - z_post) * (b[:, 2] - z_post) < 0
    w = (z_post - a[cuts, 2]) / (b[cuts, 2] - a[cuts, 2])
    section = a[cuts] + w[:, None] * (b[cuts] - a[cuts])  # the mesh's cross-section at that height
    w_post = np.ptp(section[:, :2], axis=0).max()  # the post's width (it leans: not centred on the axis)
    assert 0.05 < w_post < 0.8 * 2.0 * model.head_radius_m  # a post, narrower than the head
    base = v[:, 2] < -0.95 * model.height_m
    assert base.any() and np.ptp(v[base, :2], axis=0).max() > w_post  # and a base plate wider than the post
    clip = _clips(rec)["/meshcat/" + BOLLARD]  # the mesh rides on the node that follows the truth
    np.testing.assert_allclose(_track(clip, ".position")[0], doc["bollard_true"]["p_top_base"][0], atol=1e-9)


def test_a_log_of_another_bollard_is_refused_not_drawn_wrong(doc, robot, model) -> None:
    import dataclasses

    bigger = dataclasses.replace(model, head_radius_m=model.head_radius_m + 0.01)
    vis, _ = recording_visualizer()
    with pytest.raises(LogError) as err:
        build_cell_scene(vis, parse_log(doc), robot, load_cell(), bollard=bigger)
    assert err.value.key == "head_radius_m" and "another bollard" in str(err.value)


def test_the_tracker_estimates_and_measurements_are_drawn(drawn, doc) -> None:
    _, rec = drawn
    found = [f for f in doc["frames"] if f["estimate_p_top_base"] is not None]
    assert len(found) > 10
    cloud = rec.last("set_object", "/meshcat/tracker/estimates")["object"]["geometries"][0]
    positions = np.frombuffer(cloud["data"]["attributes"]["position"]["array"].data, np.float32).reshape(-1, 3)
    np.testing.assert_allclose(positions, [f["estimate_p_top_base"] for f in found], atol=1e-6)
    assert rec.last("set_object", "/meshcat/tracker/measurements") is not None


def test_a_recorded_run_writes_its_page_with_the_estimated_head(tmp_path, frames, robot, capsys) -> None:  # noqa: F811
    folder = tmp_path / "rec"
    _write_pcd_recording(folder, frames, robot.q_observe)
    page = tmp_path / "rec.html"
    assert cell_main(["--source", str(folder), "--method", "3dfm", "--html", str(page)]) == 4  # aborted: it ends blind
    text = page.read_text()
    assert "ABORTED: no accepted measurement" in text and "miss unknown" in text
    assert "bollard (its CAD model) at the tracker&#x27;s estimate" in text


def test_a_recorded_log_without_truth_draws_the_estimates(doc, robot) -> None:
    recorded = {**doc, "bollard_true": None}
    run = parse_log(recorded)
    vis, rec = recording_visualizer()
    build_cell_scene(vis, run, robot, load_cell())
    t_f = _frame_times(doc, PreviewConfig().animation.fps)
    found = [f for f in doc["frames"] if f["estimate_p_top_base"] is not None]
    ft = np.array([f["t_s"] for f in found])
    expect = _interp(ft, [f["estimate_p_top_base"] for f in found], np.clip(t_f, None, doc["t"][-1]))
    np.testing.assert_allclose(_track(_clips(rec)["/meshcat/" + BOLLARD], ".position"), expect, atol=1e-9)
    line = status_line(run, robot, load_cell())
    assert "miss unknown" in line and "placed" in line


def test_an_aborted_run_shows_its_reason(doc, robot) -> None:
    aborted = {**doc, "outcome": "aborted", "reason": "no accepted measurement for 0.6 s", "release_index": None}
    vis, rec = recording_visualizer()
    summary = build_cell_scene(vis, parse_log(aborted), robot)
    assert summary.message == "Aborted: no accepted measurement for 0.6 s"
    assert rec.last("set_object", paths.MESSAGE) is not None
    # never released: the eye stays at the gripper to the end
    p_eye = _track(_clips(rec)["/meshcat/" + paths.EYE], ".position")
    q_end = np.asarray(doc["q"][-1])
    p_end = (frame_transforms(robot, q_end, robot.tool_frame)[0] @ doc["T_tool0_eye"])[:3, 3]
    np.testing.assert_allclose(p_eye[-1], p_end, atol=1e-9)


def test_a_run_that_never_saw_the_bollard_draws_no_head(doc, robot) -> None:
    blind = [{**f, "found": False, "t_s": None, "p_top_base": None, "up_base": None, "estimate_p_top_base": None}
             for f in doc["frames"]]  # fmt: skip
    run = parse_log({**doc, "frames": blind, "bollard_true": None, "outcome": "aborted", "reason": "no bollard seen"})
    vis, rec = recording_visualizer()
    summary = build_cell_scene(vis, run, robot, load_cell())
    assert BOLLARD not in summary.nodes and paths.QUAY in summary.nodes and summary.message is not None
    assert "/meshcat/" + BOLLARD not in _clips(rec) and "/meshcat/" + paths.QUAY not in _clips(rec)  # the quay stands
    assert "bollard found in 0" in status_line(run, robot, None)


def _set(doc: dict[str, Any], path: str, value: Any) -> dict[str, Any]:
    bad = copy.deepcopy(doc)
    *parents, last = path.split(".")
    node: Any = bad
    for p in parents:
        node = node[int(p)] if isinstance(node, list) else node[p]
    if value is KeyError:
        del node[last]
    else:
        node[int(last) if isinstance(node, list) else last] = value
    return bad


BAD_LOGS = [
    ("q", KeyError, "'q'", "is missing"),
    ("dt_s", -0.004, "'dt_s'", "not a positive number"),
    ("t", [0.0, 0.0], "'t'", "does not increase"),
    ("q", [[0.0] * 6], "'q'", "has shape (1, 6)"),
    ("release_index", 10**6, "'release_index'", "not null or a sample index"),
    ("T_tool0_eye", np.eye(4).tolist()[:3], "'T_tool0_eye'", "has shape (3, 4)"),
    ("T_tool0_eye", (2 * np.eye(4)).tolist(), "'T_tool0_eye'", "not a rigid transform"),
    ("outcome", "maybe", "'outcome'", "not one of placed, aborted"),
    ("frames.2.estimate_p_top_base", [1.0, 2.0], "'frames[2].estimate_p_top_base'", "has shape (2,)"),
    ("frames.2.up_base", None, "'frames[2].up_base'", "is missing in a frame with a measurement"),
    ("frames.1.found", "yes", "'frames[1].found'", "not true or false"),
    ("frames.3.p_top_base", [1.0, "x", 2.0], "'frames[3].p_top_base'", "not an array of numbers"),
    ("bollard_true.up_base", [[0.0, 0.0, 1.0]], "'bollard_true.up_base'", "has shape (1, 3)"),
    ("head_radius_m", True, "'head_radius_m'", "not a positive number"),
    ("robot", 3, "'robot'", "not an arm's name"),
]


@pytest.mark.parametrize(("path", "value", "key", "problem"), BAD_LOGS, ids=[b[0] + ":" + b[3] for b in BAD_LOGS])
def test_a_bad_log_is_refused_naming_the_key(doc, path, value, key, problem) -> None:
    with pytest.raises(LogError) as err:
        parse_log(_set(doc, path, value))
    assert f"the log's {key}" in str(err.value) and problem in str(err.value)


def test_a_frame_found_but_not_yet_fused_at_the_end_is_read(doc) -> None:
    last = {**doc["frames"][-1], "found": True, "estimate_p_top_base": None, "accepted": None}
    pending = {**doc, "frames": [*doc["frames"][:-1], last]}
    run = parse_log(pending)
    assert run.n_found == sum(f["found"] for f in pending["frames"])
    assert len(run.est_t_s) == len(run.meas_t_s) - 1
    unmeasured = {**last, "t_s": None, "p_top_base": None, "up_base": None}
    run = parse_log({**doc, "frames": [*doc["frames"][:-1], unmeasured]})
    assert len(run.meas_t_s) == len(run.est_t_s) == len(doc["frames"]) - 1


def test_a_foreign_json_is_refused() -> None:
    with pytest.raises(LogError, match=r"'\(top level\)' is a JSON list"):
        parse_log([1, 2])
    with pytest.raises(LogError, match="'outcome' is missing: not a mooring.cell log"):
        parse_log({"detection": {}, "plan": None})  # mooring.plan's --json


def test_a_log_of_another_arm_is_refused_and_an_older_log_is_read(doc, robot) -> None:
    with pytest.raises(LogError, match="'robot' is 'ur10', but the preview is for 'abb_irb4600'"):
        check_robot(parse_log({**doc, "robot": "ur10"}), robot)
    older = {k: v for k, v in doc.items() if k != "robot"}
    check_robot(parse_log(older), robot)  # no name: the joint count and limits decide
    seven = {**older, "q": [row + [0.0] for row in doc["q"]]}
    with pytest.raises(LogError, match="'q' has 7 joints per sample, but robot 'abb_irb4600' has 6"):
        check_robot(parse_log(seven), robot)
    wild = {**older, "q": [[10.0] + row[1:] for row in doc["q"]]}
    with pytest.raises(LogError, match="sample 0 has joint joint_1 = 10.0000 rad outside"):
        check_robot(parse_log(wild), robot)


def test_view_cli_writes_a_page_and_refuses_bad_logs(run_files, tmp_path, capsys) -> None:
    page = tmp_path / "view.html"
    assert view.main([str(run_files[0]), "--html", str(page)]) == 0
    assert 'id="preview-status"' in page.read_text()
    foreign = tmp_path / "plan.json"
    foreign.write_text(json.dumps({"detection": {"found": True}}))
    capsys.readouterr()
    assert view.main([str(foreign), "--html", str(tmp_path / "x.html")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'outcome' is missing" in err
    broken = tmp_path / "broken.json"
    broken.write_text('{"outcome": ')
    assert view.main([str(broken)]) == 2
    assert "is not JSON (line 1" in capsys.readouterr().err
    assert view.main([str(run_files[0]), "--robot", "ur10", "--html", str(tmp_path / "y.html")]) == 2
    assert "'robot' is 'abb_irb4600', but the preview is for 'ur10'" in capsys.readouterr().err
    assert not (tmp_path / "x.html").exists() and not (tmp_path / "y.html").exists()
    assert view.main([str(run_files[0]), "--html", str(run_files[0])]) == 2  # never over its input
    assert "is an input of this run" in capsys.readouterr().err


def test_cell_cli_refuses_a_bad_output_path_before_any_work(tmp_path, monkeypatch, capsys) -> None:
    import mooring.pipeline

    def no_work(*args: object, **kwargs: object) -> None:
        raise AssertionError("the run started before its output path was checked")

    monkeypatch.setattr(mooring.pipeline.MooringPipeline, "from_config", no_work)
    assert cell_main(["--source", "sim", "--html", str(tmp_path)]) == 2
    assert "is a directory, not a file" in capsys.readouterr().err
    assert cell_main(["--source", "sim", "--html", str(tmp_path / "new") + "/"]) == 2
    assert "names a folder, not a file" in capsys.readouterr().err and not (tmp_path / "new").exists()
    assert cell_main(["--source", "sim", "--json", str(tmp_path / "a"), "--html", str(tmp_path / "a")]) == 2
    assert "is also given to --json" in capsys.readouterr().err


def test_view_serves_the_run_live_on_loopback_until_ctrl_c(run_files) -> None:
    child = subprocess.Popen(
        [sys.executable, "-m", "mooring.cell.view", str(run_files[0])], cwd=REPO, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(REPO)},
    )  # fmt: skip
    try:
        assert child.stdout is not None
        lines = [child.stdout.readline() for _ in range(2)]
        assert "placed" in lines[0] and lines[1].startswith("preview  http://127.0.0.1:"), lines
        url = lines[1].split()[1]
        with urllib.request.urlopen(url, timeout=10) as page:
            assert page.status == 200
        time.sleep(0.5)  # into wait()
        child.send_signal(signal.SIGINT)
        assert child.wait(timeout=EXIT_WAIT_S) == 0
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
