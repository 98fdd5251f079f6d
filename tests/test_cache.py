"""The artefact cache (perception.cache): under $XDG_CACHE_HOME, keyed by the inputs' content; a stale or
corrupt entry is rebuilt, never used; the cached bollard model and lookup tables equal freshly built ones."""

from __future__ import annotations

import dataclasses
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from perception import cache
from perception.config import PerceptionConfig
from perception.icp import TemplateMatcher
from perception.model import load_bollard_model, measure_bollard_model
from perception.template import cad_template

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def home(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.delenv(cache.DISABLE_ENV, raising=False)
    return tmp_path / "xdg" / "mooring"


class Builder:
    def __init__(self, value: float = 1.0) -> None:
        self.calls = 0
        self.value = value

    def __call__(self) -> dict[str, np.ndarray]:
        self.calls += 1
        return {"a": np.arange(5) * self.value, "b": np.eye(3)}


def _entry(home: Path, kind: str) -> Path:
    (path,) = (home / "artefacts" / kind).glob("*.npz")
    return path


def test_an_entry_is_built_once_then_read(home: Path) -> None:
    build = Builder()
    first, hit1 = cache.cached_arrays("demo", {"x": 1}, build)
    again, hit2 = cache.cached_arrays("demo", {"x": 1}, build)
    assert (hit1, hit2, build.calls) == (False, True, 1)
    np.testing.assert_array_equal(first["a"], again["a"])
    assert _entry(home, "demo").parent == home / "artefacts" / "demo"  # under $XDG_CACHE_HOME/mooring


def test_other_inputs_are_another_entry(home: Path) -> None:
    build = Builder()
    cache.cached_arrays("demo", {"x": 1}, build)
    _, hit = cache.cached_arrays("demo", {"x": 2}, Builder(2.0))
    assert not hit and len(list((home / "artefacts" / "demo").glob("*.npz"))) == 2


@pytest.mark.parametrize(
    "damage",
    [
        lambda p: p.write_bytes(b"not a zip file at all"),
        lambda p: p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2]),  # truncated
        lambda p: p.write_bytes(b""),
    ],
    ids=["garbage", "truncated", "empty"],
)
def test_a_corrupt_entry_is_rebuilt_and_replaced(home: Path, damage) -> None:  # type: ignore[no-untyped-def]
    cache.cached_arrays("demo", {"x": 1}, Builder())
    damage(_entry(home, "demo"))
    build = Builder()
    arrays, hit = cache.cached_arrays("demo", {"x": 1}, build)
    assert not hit and build.calls == 1
    np.testing.assert_array_equal(arrays["a"], np.arange(5))
    assert cache.cached_arrays("demo", {"x": 1}, Builder())[1]  # the replacement is whole


def test_a_stale_entry_is_rebuilt(home: Path) -> None:
    """An entry under another input's name (its key inside says so) or whose arrays changed after it was
    written (its digest says so) is never used."""
    cache.cached_arrays("demo", {"x": 1}, Builder())
    old = _entry(home, "demo")
    cache.cached_arrays("demo", {"x": 2}, Builder(7.0))
    other = next(p for p in old.parent.glob("*.npz") if p != old)
    shutil.copyfile(other, old)  # x = 2's entry under x = 1's name
    arrays, hit = cache.cached_arrays("demo", {"x": 1}, Builder())
    assert not hit and arrays["a"][1] == 1.0
    with np.load(old) as z:  # the same key, an array changed: the digest no longer matches
        content = {k: z[k] for k in z.files}
    content["a"] = content["a"] + 1.0
    np.savez(old, **content)
    arrays, hit = cache.cached_arrays("demo", {"x": 1}, Builder())
    assert not hit and arrays["a"][1] == 1.0


def test_an_entry_the_validator_refuses_is_rebuilt(home: Path) -> None:
    cache.cached_arrays("demo", {"x": 1}, Builder())
    build = Builder()
    _, hit = cache.cached_arrays("demo", {"x": 1}, build, valid=lambda a: a["a"].max() > 100)
    assert not hit and build.calls == 1


def test_the_cache_can_be_switched_off(home: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(cache.DISABLE_ENV, "off")
    build = Builder()
    cache.cached_arrays("demo", {"x": 1}, build)
    cache.cached_arrays("demo", {"x": 1}, build)
    assert build.calls == 2 and not (home / "artefacts").exists()


def test_the_cached_bollard_model_is_the_measured_one_and_follows_the_mesh(home: Path, tmp_path: Path) -> None:
    config = PerceptionConfig().bollard
    model = load_bollard_model(config)  # built and stored
    cached = load_bollard_model(config)  # read back
    fresh = measure_bollard_model(Path(model.source), config)
    for name in ("vertices", "faces", "face_normals", "face_areas", "top_centroid"):
        np.testing.assert_array_equal(getattr(cached, name), getattr(fresh, name))
    assert cached.head_radius_m == fresh.head_radius_m and cached.height_m == fresh.height_m
    # Another mesh content under the same file name is another entry: the model follows the content.
    mesh = tmp_path / "mesh.obj"
    text = Path(model.source).read_text()
    mesh.write_text(text)
    first = load_bollard_model(dataclasses.replace(config, type="tb50", mesh=str(mesh)))
    mesh.write_text("\n".join(_scaled(line, 1.1) for line in text.splitlines()))  # the same file, 10 % larger
    taller = load_bollard_model(dataclasses.replace(config, type="tb50", mesh=str(mesh)))
    assert taller.height_m == pytest.approx(1.1 * first.height_m, rel=1e-6)
    # A corrupt model entry is rebuilt: the same model as measured.
    for path in (home / "artefacts" / "bollard-model").glob("*.npz"):
        path.write_bytes(b"PK\x03\x04 broken")
    again = load_bollard_model(config)
    np.testing.assert_array_equal(again.vertices, fresh.vertices)


def _scaled(line: str, factor: float) -> str:
    if not line.startswith("v "):
        return line
    return "v " + " ".join(f"{factor * float(t):.9g}" for t in line.split()[1:4])


def _cached_table_rewritten(home: Path, edit: Callable[[np.ndarray], np.ndarray]) -> tuple[np.ndarray, np.ndarray, int]:
    """Build the CAD template's lookup table, rewrite its cache entry's table as ``edit`` makes it (the
    digest made right, as a crafted file would), build it again: ``(fresh table, table after, points)``."""
    config = PerceptionConfig()
    tpl = cad_template(load_bollard_model(config.bollard), config)
    fresh = TemplateMatcher(tpl.points, tpl.normals)
    (path,) = (home / "artefacts" / "template-lut").glob("*.npz")
    with np.load(path) as z:
        content = {k: z[k] for k in z.files}
    arrays = {"origin": content["origin"], "dims": content["dims"], "lut": edit(content["lut"].copy())}
    np.savez(path, __key__=content["__key__"], __digest__=np.array(cache.array_digest(arrays)), **arrays)
    again = TemplateMatcher(tpl.points, tpl.normals)
    return fresh.lut, again.lut, len(tpl.points)


def test_a_lookup_table_out_of_range_is_rebuilt(home: Path) -> None:
    """An entry whose digest is right but whose indices would read outside the template (a crafted file)
    fails validation and is rebuilt: the compiled lookups never see it."""

    def past_the_rows(lut: np.ndarray) -> np.ndarray:
        lut[0] = int(lut.max()) + 100  # past the template's rows and its sentinel
        return lut

    fresh, again, n_points = _cached_table_rewritten(home, past_the_rows)
    np.testing.assert_array_equal(again, fresh)
    assert int(again.max()) <= n_points


def test_a_lookup_table_of_another_index_type_is_rebuilt(home: Path) -> None:
    """An entry written with another integer type (a table from before its entries became 16-bit) fails
    validation and is rebuilt."""
    fresh, again, _ = _cached_table_rewritten(home, lambda lut: lut.astype(np.int32))
    assert again.dtype == fresh.dtype
    np.testing.assert_array_equal(again, fresh)


def test_nothing_is_written_inside_the_package(home: Path) -> None:
    before = {p for p in (REPO / "perception").rglob("*.npz")} | {p for p in (REPO / "data").rglob("*.npz")}
    config = PerceptionConfig()
    cad_template(load_bollard_model(config.bollard), config)
    after = {p for p in (REPO / "perception").rglob("*.npz")} | {p for p in (REPO / "data").rglob("*.npz")}
    assert after == before and any((home / "artefacts").rglob("*.npz"))


def test_entries_unused_for_a_month_are_removed_when_their_kind_is_written(home: Path) -> None:
    """Each edit of the building code is a new key: the old entries go once unused for UNUSED_DAYS, while
    one that is still read is kept (a hit marks it used), and a killed writer's temporary file goes too."""
    import os
    import time

    folder = home / "artefacts" / "demo"
    read, unread = {"x": 1}, {"x": 2}
    cache.cached_arrays("demo", read, Builder())
    cache.cached_arrays("demo", unread, Builder(2.0))
    path = {name: folder / f"{cache.artefact_key('demo', k)}.npz" for name, k in (("read", read), ("unread", unread))}
    left, fresh = folder / ".left-by-a-killed-writer.part", folder / ".being-written.part"
    left.write_bytes(b"half")
    fresh.write_bytes(b"half")
    month_ago = time.time() - (cache.UNUSED_DAYS + 1) * 86400.0
    for old in (path["read"], path["unread"], left):
        os.utime(old, (month_ago, month_ago))
    assert cache.cached_arrays("demo", read, Builder())[1]  # a hit: marked used now
    assert not cache.cached_arrays("demo", {"x": 3}, Builder(3.0))[1]  # a new entry of the kind: prunes
    assert path["read"].is_file() and fresh.is_file()
    assert not path["unread"].exists() and not left.exists()
    build = Builder(2.0)
    again, hit = cache.cached_arrays("demo", unread, build)  # the removed entry is simply built again
    assert not hit and build.calls == 1 and path["unread"].is_file()
    np.testing.assert_array_equal(again["a"], np.arange(5) * 2.0)
