"""A seeded sample of the fuzz campaign (``scripts/fuzz.py``; ``make fuzz`` runs all of it).

Each case is a subprocess of ``python -m mooring.plan``; the sample is drawn from the cases that refuse
before planning, so it stays within about a minute on this machine. The summary (counts, worst memory,
worst time) is printed (``pytest -s`` shows it).
"""

from __future__ import annotations

import hashlib
import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fuzz() -> ModuleType:
    spec = importlib.util.spec_from_file_location("fuzz_campaign", ROOT / "scripts" / "fuzz.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses resolve their module by name
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def cases(fuzz: ModuleType) -> list:
    return fuzz.all_cases(seed=0)


def _digest(cases: list) -> str:
    h = hashlib.sha256()
    for c in cases:
        h.update(repr((c.name, c.family, c.argv, sorted(c.expect))).encode())
        for name, content in sorted(c.files.items()):
            h.update(name.encode() + (content if isinstance(content, bytes) else b"<made>"))
    return h.hexdigest()


def test_the_campaign_is_hundreds_of_seeded_cases(fuzz: ModuleType, cases: list) -> None:
    families = {f: sum(c.family == f for c in cases) for f in ("pcd", "args", "config")}
    assert families["pcd"] >= 300 and families["args"] >= 100 and families["config"] >= 60
    assert _digest(fuzz.all_cases(seed=0)) == _digest(cases)  # the same seed, the same campaign
    assert _digest(fuzz.all_cases(seed=1)) != _digest(cases)


def test_a_seeded_sample_refuses_cleanly_within_bounds(fuzz: ModuleType, cases: list) -> None:
    import random

    early = [c for c in cases if c.early]
    sample = random.Random(0).sample(early, 24)
    fuzz.warm_up()
    outcomes = fuzz.run_cases(sample, jobs=2)
    text, n_failing = fuzz.summarise(outcomes, sum(o.wall_s for o in outcomes) / 2)
    print("\n" + text)
    failing = [f"{o.case.family}/{o.case.name}: {o.problems}" for o in outcomes if o.problems]
    assert n_failing == 0, failing
    assert max(o.rss_bytes for o in outcomes) < fuzz.MAX_RSS_BYTES
