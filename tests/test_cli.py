"""The main job's contract: ``python -m mooring.plan SCENE.pcd`` (JSON output, CSV, exit codes, messages)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mooring.plan import main
from perception._compile import aot_module
from perception.io import read_pcd, write_pcd
from perception.scan import Scan

ROOT = Path(__file__).resolve().parents[1]
SCAN = ROOT / "data" / "scans" / "point_cloud_54.pcd"
CONFIG = ROOT / "config" / "mooring.toml"


def run(capsys: pytest.CaptureFixture[str], *args: str | Path) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def planned(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, dict, Path]:
    out = tmp_path_factory.mktemp("plan")
    code = main([str(SCAN), "--json", str(out / "out.json"), "--csv", str(out / "traj.csv"), "-q"])
    return code, json.loads((out / "out.json").read_text()), out


def test_plan_writes_the_output_contract(planned: tuple[int, dict, Path]) -> None:
    code, doc, _ = planned
    assert code == 0
    assert set(doc) >= {"scene", "method", "bollard", "plan", "timing_ms"}
    assert doc["method"] == "mfcm" and doc["scene"].endswith("point_cloud_54.pcd")
    b = doc["bollard"]
    assert b["found"] is True and b["reason"] is None
    assert len(b["p_lidar"]) == 3 and len(b["p_base"]) == 3
    assert isinstance(b["n_points"], int) and b["n_points"] > 0 and 0.0 < b["fitness"] <= 1.0
    # The head top is about 1.15 m below the lidar in this (level) scan.
    assert -1.25 < b["p_lidar"][1] < -1.05
    p = doc["plan"]
    assert p["ok"] is True and p["reason"] is None
    q, t = np.array(p["q"]), np.array(p["t"])
    assert q.shape == (len(t), len(p["joint_names"])) == (len(t), 6)
    assert np.allclose(np.diff(t), p["dt_s"]) and p["dt_s"] == pytest.approx(0.004)
    assert p["duration_s"] == pytest.approx(t[-1])
    assert set(doc["timing_ms"]) >= {"read", "perceive", "plan"}


def test_p_base_is_the_lidar_point_mapped_by_the_arm_kinematics(planned: tuple[int, dict, Path]) -> None:
    import robots
    from robots.kinematics import T_base_lidar

    _, doc, _ = planned
    robot = robots.load(doc["robot"])
    T = T_base_lidar(robot, np.array(doc["q_scan"]))
    expected = T[:3, :3] @ np.array(doc["bollard"]["p_lidar"]) + T[:3, 3]
    assert np.allclose(doc["bollard"]["p_base"], expected, atol=1e-9)


def test_csv_holds_the_sampled_trajectory(planned: tuple[int, dict, Path]) -> None:
    _, doc, out = planned
    table = np.genfromtxt(out / "traj.csv", delimiter=",", names=True)
    assert len(table) == len(doc["plan"]["t"])
    assert np.allclose(table["q_joint_1_rad"], np.array(doc["plan"]["q"])[:, 0], atol=1e-8)


def _write(path: Path, text: str | bytes) -> Path:
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return path


@pytest.mark.parametrize(
    "name, content, words",
    [
        ("empty.pcd", b"", "empty"),
        ("passwd.pcd", "root:x:0:0:root:/root:/bin/bash\n", "not a PCD"),
        (
            "typo.pcd",
            "VERSION 0.7\nFEILDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\n"
            "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 1\nDATA ascii\n1 2 3\n",
            "FEILDS",
        ),
        (
            "count.pcd",
            "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\n"
            "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA ascii\n1 2 3\n4 5 6\n",
            "POINTS",
        ),
        (
            "short.pcd",
            "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\n"
            "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n1 2 3\n",
            "2",
        ),
        (
            "nan.pcd",
            "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\n"
            "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n1 2 3\nnan 5 6\n",
            "NaN",
        ),
    ],
)
def test_bad_scans_exit_2_with_one_sentence(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str, content: str | bytes, words: str
) -> None:
    code, out, err = run(capsys, _write(tmp_path / name, content))
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and words.lower() in lines[0].lower()
    assert "Traceback" not in err


def test_truncated_binary_scan_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = SCAN.read_bytes()
    code, _, err = run(capsys, _write(tmp_path / "cut.pcd", data[: len(data) // 2]))
    assert code == 2 and "error:" in err


def test_missing_scan_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(capsys, "no/such/scan.pcd")
    assert code == 2 and "does not exist" in err


@pytest.mark.parametrize(
    "joints, words", [("1,2,3", "6"), ("0,0,0,0,0,x", "numbers"), ("0,0,0,0,9,0", "outside its limits")]
)
def test_bad_joints_exit_2(capsys: pytest.CaptureFixture[str], joints: str, words: str) -> None:
    code, _, err = run(capsys, SCAN, "--joints", joints)
    assert code == 2 and words in err


def _without_bollard(scan: Scan, p_lidar: np.ndarray, radius_m: float) -> Scan:
    pts = scan.points.copy()
    xyz = np.stack([pts["x"], pts["y"], pts["z"]], axis=1).astype(float)
    lateral = xyz - p_lidar
    lateral[:, 1] = 0.0  # distance from the head's vertical axis (lidar +y is about up in this scan)
    cut = (np.linalg.norm(lateral, axis=1) < radius_m) & (xyz[:, 1] > p_lidar[1] - 0.35)
    for f in ("x", "y", "z"):
        pts[f][cut] = 0.0
    return Scan(points=pts, width=scan.width, height=scan.height, order=scan.order, source="cut")


def test_scan_without_bollard_exits_3_with_reason(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], planned: tuple[int, dict, Path]
) -> None:
    _, doc, _ = planned
    cut = _without_bollard(read_pcd(SCAN), np.array(doc["bollard"]["p_lidar"]), 0.35)
    path = write_pcd(tmp_path / "no_bollard.pcd", cut)
    code, _, err = run(capsys, path, "--json", tmp_path / "o.json", "-q")
    assert code == 3 and "no bollard" in err
    # one line, which also says the observation pose was assumed (no joints.csv beside this scan)
    assert len(err.strip().splitlines()) == 1 and "observation pose" in err
    res = json.loads((tmp_path / "o.json").read_text())
    assert res["bollard"]["found"] is False and res["bollard"]["reason"]
    assert res["bollard"]["p_lidar"] is None and res["plan"]["ok"] is False


def test_the_entry_point_leaves_with_its_outputs_and_its_one_line(
    tmp_path: Path, planned: tuple[int, dict, Path]
) -> None:
    """``cli`` leaves by ``os._exit`` (no interpreter finalisation): the JSON is whole, the summary on a
    pipe and the refusal's one line on stderr are flushed, and the status is the exit code (3 here)."""
    _, doc, _ = planned
    path = write_pcd(
        tmp_path / "no_bollard.pcd", _without_bollard(read_pcd(SCAN), np.array(doc["bollard"]["p_lidar"]), 0.35)
    )
    proc = subprocess.run(
        [sys.executable, "-m", "mooring.plan", str(path), "--json", str(tmp_path / "o.json")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert proc.returncode == 3
    assert proc.stdout.splitlines()[-1].startswith("bollard  NOT FOUND:")
    assert len(proc.stderr.strip().splitlines()) == 1 and proc.stderr.startswith("error: no bollard found")
    assert json.loads((tmp_path / "o.json").read_text())["bollard"]["found"] is False
    assert sorted(p.name for p in tmp_path.iterdir()) == ["no_bollard.pcd", "o.json"]  # no temporary left


def test_too_small_an_eye_exits_4(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = CONFIG.read_text().replace("eye_diameter_m = 0.62", "eye_diameter_m = 0.30", 1)
    config = _write(tmp_path / "mooring.toml", text)
    code, _, err = run(capsys, SCAN, "--config", config, "--json", tmp_path / "o.json", "-q")
    assert code == 4 and "margin" in err
    res = json.loads((tmp_path / "o.json").read_text())
    assert res["bollard"]["found"] is True and res["plan"]["ok"] is False
    assert res["plan"]["error"] == "InsufficientMargin" and res["plan"]["q"] == []


def test_bad_config_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = _write(tmp_path / "bad.toml", "[app]\nrobto = 'abb'\n")
    code, _, err = run(capsys, SCAN, "--config", config)
    assert code == 2 and "robto" in err


def test_entry_point_prints_positions_and_duration() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "mooring.plan", str(SCAN)], capture_output=True, text=True, cwd=ROOT, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    assert "p_lidar" in proc.stdout and "p_base" in proc.stdout and "plan     OK" in proc.stdout


def test_html_preview_is_one_self_contained_page(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, SCAN, "--html", tmp_path / "p.html")
    assert code == 0 and "preview  written to" in out
    page = (tmp_path / "p.html").read_text()
    assert "<html" in page.lower() and len(page) > 100_000  # the viewer's JavaScript is inlined
    assert 'src="http' not in page and "src='http" not in page  # nothing to fetch: it opens offline


# --- every bad input: exit 2 and one sentence, checked before any work --------------------------------


def _one_line_refusal(code: int, err: str) -> str:
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err and len(lines[0]) <= 500
    return lines[0]


ROW_0 = "-0.587572277,0.382233287,0.024331116,0.344091076,1.710502795,0.903633625"  # joints.csv's scan 0


def test_negative_joints_in_the_readme_form(capsys: pytest.CaptureFixture[str]) -> None:
    scan_0 = ROOT / "data" / "scans" / "point_cloud_0.pcd"
    code, out, err = run(capsys, scan_0, "--joints", ROW_0)
    assert code == 0, err
    assert "p_base" in out


@pytest.mark.parametrize(
    "joints, words",
    [
        ("1e400,0,0,0,0,0", "'1e400'"), ("\u0663,0,0,0,0,0", "field 1"), ("0x1,0,0,0,0,0", "'0x1'"),
        ("1_0,0,0,0,0,0", "'1_0'"), ("nan,0,0,0,0,0", "'nan'"), ("0,-inf,0,0,0,0", "'-inf'"),
        ("0,,0,0,0,0", "field 2"), ("0,0,0,0,0,0,", "field 7"), ("", "is empty"), ("deg:", "is empty"),
        ("9" * 3000, "(3000 characters)"),
    ],
)  # fmt: skip
def test_odd_joints_are_refused_before_any_work(capsys: pytest.CaptureFixture[str], joints: str, words: str) -> None:
    code, _, err = run(capsys, "no/such/scan.pcd", "--joints", joints)  # refused before the scan is read
    assert words in _one_line_refusal(code, err)


def test_joint_count_is_the_arms(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(capsys, SCAN, "--joints", "-0.8,0.3")
    assert "must be 6 comma-separated numbers, got 2 fields" in _one_line_refusal(code, err)


@pytest.mark.parametrize(
    "args, words",
    [
        ((), "required: scene"), (("--bogus",), "unrecognized arguments: --bogus"),
        (("--method", "icp"), "invalid choice"), (("--joints",), "expected one argument"),
        (("--seed", "1_0"), "'1_0' is not an integer in plain digits"), (("--seed", "\u0663"), "plain digits"),
    ],
)  # fmt: skip
def test_bad_command_lines_are_one_sentence(capsys: pytest.CaptureFixture[str], args: tuple, words: str) -> None:
    code, _, err = run(capsys, *([SCAN] if args else []), *args)
    assert words in _one_line_refusal(code, err)


@pytest.mark.parametrize(
    "option, target, words",
    [
        ("--json", "{tmp}", "is a directory"), ("--csv", "{scan}/t.csv", "is a file, not a folder"),
        ("--json", "/dev/full", "not a regular file"), ("--html", "/dev/null", "not a regular file"),
        ("--json", "{scan}", "is an input of this run"), ("--json", "", "names a folder"),
    ],
)  # fmt: skip
def test_bad_output_paths_are_refused_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], option: str, target: str, words: str
) -> None:
    broken = _write(tmp_path / "broken.pcd", b"not a scan")  # the output is checked first
    path = target.format(tmp=tmp_path, scan=broken)
    code, _, err = run(capsys, broken, option, path)
    assert words in _one_line_refusal(code, err) and option in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken.pcd"]


def test_one_path_for_two_outputs_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(capsys, SCAN, "--json", tmp_path / "o", "--csv", tmp_path / "o")
    assert "is also given to --json" in _one_line_refusal(code, err)


def test_a_full_disk_leaves_no_half_written_output(tmp_path: Path) -> None:
    """The JSON is about 160 kB: with a 64 kB file size limit (and SIGXFSZ ignored, so writing fails with
    EFBIG as on a full disk) the run is refused and the previous file is left whole."""
    import resource
    import signal

    old = _write(tmp_path / "plan.json", '{"old": true}')

    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, 64 * 1024))

    proc = subprocess.run(
        [sys.executable, "-m", "mooring.plan", str(SCAN), "--json", str(old), "-q"],
        capture_output=True, text=True, cwd=ROOT, timeout=300, preexec_fn=limit,
    )  # fmt: skip
    assert "could not be written (file too large)" in _one_line_refusal(proc.returncode, proc.stderr)
    assert old.read_text() == '{"old": true}' and sorted(p.name for p in tmp_path.iterdir()) == ["plan.json"]


@pytest.mark.parametrize(
    "kind, words",
    [
        ("nan", "q2 = 'nan', not a finite number"), ("not-utf8", "is not UTF-8"), ("directory", "is a directory"),
        ("fifo", "is a FIFO"), ("short", "lacks q1..q6"),
    ],
)  # fmt: skip
def test_bad_joints_file_beside_the_scan(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str, words: str
) -> None:
    import os

    scan = _write(tmp_path / SCAN.name, SCAN.read_bytes())
    joints = tmp_path / "joints.csv"
    header = "robot,scene,q1,q2,q3,q4,q5,q6"
    row = f"abb_irb4600,{SCAN.name},0.0,0.1,0.2,0.0,1.3,1.5"
    if kind == "nan":
        joints.write_text(f"{header}\n{row.replace('0.1', 'nan')}\n")
    elif kind == "not-utf8":
        joints.write_bytes(header.encode() + b"\n" + row.encode().replace(b"0.1", b"\xff") + b"\n")
    elif kind == "directory":
        joints.mkdir()
    elif kind == "fifo":
        os.mkfifo(joints)
    else:
        joints.write_text(f"{header}\nabb_irb4600,{SCAN.name},0,0\n")
    code, _, err = run(capsys, scan)
    assert words in _one_line_refusal(code, err)


@pytest.mark.parametrize("kind", ["fifo", "dev-zero", "directory"])
def test_config_must_be_a_regular_file(tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str) -> None:
    import os

    config = tmp_path / "site.toml"
    if kind == "fifo":
        os.mkfifo(config)
    elif kind == "dev-zero":
        config.symlink_to("/dev/zero")
    else:
        config.mkdir()
    code, _, err = run(capsys, SCAN, "--config", config)
    assert "not a regular file" in _one_line_refusal(code, err)


def test_garbage_template_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    template = _write(tmp_path / "t.npz", (ROOT / "data" / "templates" / "calibration_99.npz").read_bytes()[:3000])
    text = CONFIG.read_text().replace("data/templates/calibration_99.npz", str(template))
    code, _, err = run(capsys, SCAN, "--config", _write(tmp_path / "site.toml", text))
    assert "template" in _one_line_refusal(code, err)


def test_panda_is_a_clean_refusal_or_a_plan(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = CONFIG.read_text().replace('robot = "abb_irb4600"', 'robot = "panda"')
    config = _write(tmp_path / "site.toml", text)
    code, _, err = run(capsys, SCAN, "--config", config, "--joints", "0,-0.5,0,-2.0,0,1.6,0.8")
    assert code in (0, 2, 3, 4) and "Traceback" not in err
    if code:
        assert len(err.strip().splitlines()) == 1


def test_ctrl_c_is_exit_130_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from mooring.pipeline import MooringPipeline

    def interrupted(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(MooringPipeline, "run", interrupted)
    code, _, err = run(capsys, SCAN, "--json", tmp_path / "o.json", "--csv", tmp_path / "t.csv")
    assert code == 130 and err.strip().splitlines() == [
        "error: interrupted (Ctrl-C): no plan was made and no output was written"
    ]
    assert not any(tmp_path.iterdir())


def test_sigint_during_a_run_is_not_success() -> None:
    import signal

    # The run is held inside its work (the pipeline's run waits 30 s first) and interrupted there: a plan
    # now takes well under a second, so a signal timed by the clock would often come after the end. The
    # child says on stderr when it is in; the signal comes then.
    code = (
        "import sys, time\n"
        "from mooring.pipeline import MooringPipeline\n"
        "from mooring.plan import cli\n"
        "original = MooringPipeline.run\n"
        "def held(self, *args, **kwargs):\n"
        "    print('in the run', file=sys.stderr, flush=True)\n"
        "    time.sleep(30.0)\n"
        "    return original(self, *args, **kwargs)\n"
        "MooringPipeline.run = held\n"
        "sys.argv = ['mooring.plan', sys.argv[1], '-q']\n"
        "cli()\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code, str(SCAN)], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    assert proc.stderr.readline().strip() == "in the run"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err


# --- no writes outside the requested outputs ----------------------------------------------------------


def _retyped(scan: Scan, numpy_type: str) -> Scan:
    dtype = np.dtype([(n, numpy_type if n in "xyz" else scan.points.dtype[n]) for n in scan.points.dtype.names or ()])
    pts = np.zeros(len(scan.points), dtype)
    for n in scan.points.dtype.names or ():
        pts[n] = scan.points[n] if n not in "xyz" or dtype[n].kind == "f" else np.round(scan.points[n] * 100)
    return Scan(points=pts, width=scan.width, height=scan.height, order=scan.order)


def _tree(root: Path) -> dict[str, tuple[int, int]]:
    """Size and time of every file of the checkout but git's, the Makefile's ``out/`` and the environment
    ``.venv`` (the libraries' own caches there are written by the tests running beside this one)."""
    return {
        str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in root.rglob("*")
        if p.is_file() and ".git" not in p.parts and p.parts[len(root.parts)] not in ("out", ".venv")
    }


def test_a_plan_writes_nothing_in_the_package_tree(tmp_path: Path) -> None:
    """Double and integer x/y/z (which once made numba compile and cache new specialisations beside the
    code) and a normal scan: afterwards the tree is unchanged and the outputs are exactly the requested."""
    from perception._kernels import kernel_cache_dir

    scans = [SCAN]
    for kind in ("<f8", "<i4"):
        scans.append(write_pcd(tmp_path / f"scan_{kind[1:]}.pcd", _retyped(read_pcd(SCAN), kind), data="binary"))
    subprocess.run([sys.executable, "-m", "mooring.plan", str(SCAN), "-q"], cwd=ROOT, timeout=300)  # .pyc, cache
    # Every module's bytecode now, as an import would write it: tests running in parallel (pytest-xdist)
    # then import without writing into the tree either, and the comparison sees only what the plans write.
    folders = [str(p.parent) for p in ROOT.glob("*/__init__.py")] + [str(ROOT / "scripts"), str(ROOT / "examples")]
    subprocess.run([sys.executable, "-m", "compileall", "-q", *folders], cwd=ROOT, timeout=300, check=True)
    before = _tree(ROOT)
    codes = []
    for i, scan in enumerate(scans):
        out = tmp_path / f"out{i}"
        cmd = [str(scan), "--json", str(out / "plan.json"), "--csv", str(out / "traj.csv"), "-q"]
        proc = subprocess.run([sys.executable, "-m", "mooring.plan", *cmd], cwd=ROOT, timeout=300)
        codes.append(proc.returncode)
        assert sorted(p.name for p in out.iterdir()) == (["plan.json", "traj.csv"] if proc.returncode == 0 else
                                                        ["plan.json"])  # fmt: skip
    assert codes[0] == 0 and codes[1] == 0 and codes[2] == 3  # doubles plan; centimetre integers are no bollard
    assert _tree(ROOT) == before
    # the kernels' compiled code lives outside the tree: numba's cache, or the ahead-of-time module
    assert any(kernel_cache_dir().rglob("*_roi_mask*.nbi")) or aot_module() is not None


def test_kernels_are_compiled_once_whatever_the_coordinate_type() -> None:
    from perception import _kernels

    scan = read_pcd(SCAN)
    shift = np.zeros(scan.height, np.int64)
    masks = []
    for kind in ("<f4", "<f8", "<i4", "<u2"):
        pts = _retyped(scan, kind).points
        masks.append(_kernels.roi_mask(pts["x"], pts["y"], pts["z"], 64, 1024, True, shift, np.zeros(3), 5, 0))
    if aot_module() is None:  # numba's dispatcher: one specialisation (the ahead-of-time module has one by build)
        assert len(_kernels._roi_mask.signatures) == 1
    assert masks[0].sum() > 0 and np.array_equal(masks[0], masks[1])
