# The two commands of the README:  make plan   and   make test  (make docs: the documentation site)
VENV  ?= .venv
PY    := $(VENV)/bin/python
STAMP := $(VENV)/.installed
SCENE ?= data/scans/point_cloud_54.pcd

.PHONY: setup plan lint docs test bench evaluate preview cell-preview fuzz clean

setup: $(STAMP)

$(STAMP): pyproject.toml scripts/setup.sh
	bash scripts/setup.sh
	touch $(STAMP)

plan: $(STAMP)
	$(PY) -m mooring.plan $(SCENE) --json out/plan.json

# Lint, format and types first (configured in pyproject.toml), then the tests.
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

# The documentation site (docs/ -> out/site/), strict: a broken link or anchor, or a page left out of the nav,
# fails the build.
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --quiet

# Every test: first on every core (pytest-xdist; the tests that share a port, a file or a cache are safe in
# parallel), then the realtime ones (live 4 ms EGM cycles judged on the wall clock) alone, undisturbed.
test: lint docs
	$(PY) -m pytest -q -n auto --dist loadgroup -m "not realtime"
	$(PY) -m pytest -q -m realtime

bench: $(STAMP)
	$(PY) -m perception.bench $(SCENE)
	$(PY) -m planning.bench

# The paper's Section V study on the dataset's scans (../shared/data beside the repo, or DATA=...).
DATA ?= ../shared/data
evaluate: $(STAMP)
	$(PY) -m perception.evaluate $(DATA)/scans --reference $(DATA)/reference.csv \
	    --poses $(DATA)/scan_to_calibration.csv --config config/mooring.toml --out out/eval

# The README's screenshot: the preview page of a bundled scan, rendered by headless Chromium.
preview: $(STAMP)
	$(PY) -m mooring.plan $(SCENE) --html out/preview.html
	$(PY) -m mooring.preview.snapshot out/preview.html docs/preview.png

# The closed loop's picture: a moderate-sea run's page, played to its end (the eye left on the head).
cell-preview: $(STAMP)
	$(PY) -m mooring.cell --source sim --sea-state moderate --seed 1 --method 3dfm --json out/cell.json --html out/cell.html
	$(PY) -m mooring.preview.snapshot out/cell.html docs/cell_preview.png --played-ms 12000

# The hardening campaign: hundreds of mutated scans, arguments and configurations, each a subprocess of
# mooring.plan; prints the counts, the worst memory and time, and fails on any traceback, hang or bad exit.
fuzz: $(STAMP)
	$(PY) scripts/fuzz.py --seed 0 -j 2

clean:
	rm -rf out .pytest_cache
