"""The one configuration loader (configkit) and the site configuration (mooring.config).

Every kind of bad value in every section is refused with one sentence naming the file, the dotted key and
the value; the CLI exits 2 on it before any work; the effective configuration dumps to TOML that loads
back equal; every number of the site configuration has a declared range.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path

import pytest

import configkit
from configkit import ConfigError, setting
from configkit.schema import spec_of
from mooring.config import SiteConfig, dump_config, load_config

ROOT = Path(__file__).resolve().parents[1]
SITE = ROOT / "config" / "mooring.toml"


@dataclass(frozen=True)
class Inner(configkit.Checked):
    n: int = setting(8, ge=1, le=100)
    x: float = setting(0.5, ge=0.0, le=1.0)
    v: tuple[float, ...] = setting((1.0, 2.0, 3.0), length=3, ge=-10.0, le=10.0)
    mode: typing.Literal["a", "b"] = "a"
    flag: bool = True
    name: str | None = None


@dataclass(frozen=True)
class Outer(configkit.Checked):
    dt_s: float = setting(0.004, ge=0.001, le=0.1, unit="s")
    inner: Inner = field(default_factory=Inner)
    required: int = setting(1, ge=0)


@pytest.mark.parametrize(
    ("data", "key", "value_text"),
    [
        ({"dt_s": -1.0}, "dt_s", "-1.0"),
        ({"dt_s": 1e-7}, "dt_s", "1e-07"),
        ({"dt_s": math.nan}, "dt_s", "nan"),
        ({"dt_s": math.inf}, "dt_s", "inf"),
        ({"dt_s": "0.004"}, "dt_s", "'0.004'"),
        ({"dt_s": True}, "dt_s", "True"),
        ({"inner": {"n": 0}}, "inner.n", "0"),
        ({"inner": {"n": 1e8}}, "inner.n", "100000000.0"),
        ({"inner": {"n": 100_000_000}}, "inner.n", "100000000"),
        ({"inner": {"n": 2.5}}, "inner.n", "2.5"),
        ({"inner": {"x": -1}}, "inner.x", "-1"),
        ({"inner": {"v": [1.0, 2.0]}}, "inner.v", "[1.0, 2.0]"),
        ({"inner": {"v": [1.0, 99.0, 2.0]}}, "inner.v[1]", "99.0"),
        ({"inner": {"v": "1,2,3"}}, "inner.v", "'1,2,3'"),
        ({"inner": {"mode": "c"}}, "inner.mode", "'c'"),
        ({"inner": {"flag": 1}}, "inner.flag", "1"),
        ({"inner": {"name": 5}}, "inner.name", "5"),
        ({"inner": 5}, "inner", "5"),
    ],
)
def test_each_kind_of_bad_value_is_one_sentence_naming_file_key_and_value(data, key, value_text) -> None:
    with pytest.raises(ConfigError) as info:
        configkit.from_mapping(Outer, data, "site.toml")
    err = info.value
    assert err.key == key and err.source == "site.toml"
    text = str(err)
    assert text.startswith(f"site.toml: {key} = {value_text} is not allowed: must be ") and text.endswith(".")
    assert "\n" not in text


def test_unknown_and_missing_keys_are_named() -> None:
    with pytest.raises(ConfigError, match=r"^f.toml: inner.nn is not a known key; \[inner\] takes") as info:
        configkit.from_mapping(Outer, {"inner": {"nn": 1}}, "f.toml")
    assert info.value.key == "inner.nn"

    @dataclass(frozen=True)
    class Needs(configkit.Checked):
        must: float = setting(ge=0.0)

    with pytest.raises(ConfigError, match=r"^f.toml: must is missing"):
        configkit.from_mapping(Needs, {}, "f.toml")


def test_left_out_keys_keep_their_defaults_and_arrays_become_tuples() -> None:
    got = configkit.from_mapping(Outer, {"inner": {"n": 3, "v": [0, 1, 2]}})
    assert got == Outer(inner=Inner(n=3, v=(0.0, 1.0, 2.0)))
    assert isinstance(got.inner.v, tuple) and all(isinstance(v, float) for v in got.inner.v)


def test_values_set_in_code_are_checked_too() -> None:
    with pytest.raises(ConfigError, match=r"^n = 0 is not allowed"):
        Inner(n=0)
    with pytest.raises(ConfigError, match=r"^collision_padding_m = -10.0 is not allowed"):
        from planning.config import PlanningConfig

        PlanningConfig(collision_padding_m=-10.0)


@pytest.mark.parametrize("content", [b"\xff\xfe not utf-8", b"[app\nrobot = 1", b"x = " + b"1" * (1 << 20)])
def test_unreadable_files_are_refused_naming_the_file(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    with pytest.raises(ConfigError) as info:
        configkit.read_toml(path)
    assert str(info.value).startswith(f"{path}: the configuration file ") and "\n" not in str(info.value)


def test_folders_devices_and_missing_files_are_refused(tmp_path: Path) -> None:
    for path, what in ((tmp_path, "not a regular file"), (Path("/dev/zero"), "not a regular file")):
        with pytest.raises(ConfigError, match=what):
            configkit.read_toml(path)
    with pytest.raises(ConfigError, match="does not exist"):
        configkit.read_toml(tmp_path / "none.toml")


def _leaves(cls: type, prefix: str = ""):
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            yield from _leaves(hint, f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}", hint, spec_of(f)


def _numeric(hint: typing.Any) -> bool:
    args = [a for a in typing.get_args(hint) if a is not type(None) and a is not Ellipsis]
    if hint in (int, float):
        return True
    return any(_numeric(a) for a in args)


def test_every_number_of_the_site_configuration_has_a_declared_range() -> None:
    unbounded = [
        key
        for key, hint, spec in _leaves(SiteConfig)
        if _numeric(hint) and (spec.ge is None and spec.gt is None or spec.le is None and spec.lt is None)
    ]
    assert unbounded == []


def test_the_bundled_site_file_loads_and_its_defaults_pass_their_own_checks() -> None:
    config = load_config(SITE)
    assert config.app.robot == "abb_irb4600" and config.app.method == "mfcm"
    assert config.perception.bollard.scale == 0.62
    configkit.check(SiteConfig())
    # The site file says what the site sets: the generic default detector needs no site template.
    assert SiteConfig().app.method == "3dfm" and SiteConfig().app.calibration_template is None


def test_dump_loads_back_to_equal_values(tmp_path: Path) -> None:
    config = load_config(SITE)
    text = dump_config(config)
    again = tmp_path / "again.toml"
    again.write_text(text)
    assert load_config(again) == config
    data = tomllib.loads(text)
    assert set(data) == {f.name for f in dataclasses.fields(SiteConfig) if f.init}  # every section written


def test_robot_and_cell_files_are_read_by_the_same_loader(tmp_path: Path) -> None:
    from robots.cell import load_cell

    text = (ROOT / "robots" / "cells" / "default.toml").read_text().replace("depth_m = 3.0", "depth_m = -3.0")
    (tmp_path / "c.toml").write_text(text)
    with pytest.raises(ConfigError) as info:
        load_cell(path=tmp_path / "c.toml")
    assert info.value.key == "quay.depth_m" and str(info.value).startswith(
        f"{tmp_path / 'c.toml'}: quay.depth_m = -3.0"
    )


def test_the_bollard_geometry_is_the_scaled_models() -> None:
    """Scale and shape are set once ([perception.bollard]); planning's head depth is measured on that model
    and the cell's nominal sizes agree with it."""
    from perception.model import load_bollard_model
    from planning.task import nominal_bollard
    from robots.cell import load_cell

    model = load_bollard_model(load_config(SITE).perception.bollard)
    cell = load_cell()
    assert nominal_bollard(cell).head_depth_m == model.head_depth_m
    assert cell.bollard.height_m == pytest.approx(model.height_m, abs=0.005)
    assert "head_depth_m" not in {f.name for f in dataclasses.fields(SiteConfig().planning)}


def test_perception_reads_its_section_or_a_file_of_its_own_tables(tmp_path: Path) -> None:
    from perception.config import PerceptionConfig

    assert PerceptionConfig.from_toml(SITE) == load_config(SITE).perception
    own = tmp_path / "perception.toml"
    own.write_text("[roi]\nexpected_depth_m = 1.3\n")
    assert PerceptionConfig.from_toml(own).roi.expected_depth_m == 1.3
    own.write_text("[roi]\nexpected_depth_m = 1.3\n[app]\nrobot = 'x'\n")  # not a site file: app is unknown here
    with pytest.raises(ConfigError, match=r"app is not a known key"):
        PerceptionConfig.from_toml(own)


def test_a_replaced_config_checks_what_was_replaced_and_trusts_its_frozen_tables() -> None:
    import dataclasses

    from configkit import ConfigError
    from perception.config import PerceptionConfig

    cfg = PerceptionConfig()
    with pytest.raises(ConfigError):
        dataclasses.replace(cfg.roi, expected_depth_m=-1.0)  # the replaced value is checked
    with pytest.raises(ConfigError):
        dataclasses.replace(cfg, roi={"expected_depth_m": 1.4})  # a table of another kind is not trusted
    with pytest.raises(ConfigError):
        dataclasses.replace(cfg, roi=cfg.icp)  # nor a checked table of another class
    moved = dataclasses.replace(cfg, roi=dataclasses.replace(cfg.roi, expected_depth_m=1.2))
    assert moved.roi.expected_depth_m == 1.2 and moved.icp is cfg.icp
