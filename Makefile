# The two commands of the README:  make plan   and   make test
VENV  ?= .venv
PY    := $(VENV)/bin/python
STAMP := $(VENV)/.installed
SCENE ?= data/scans/point_cloud_54.pcd

.PHONY: setup plan test bench evaluate preview clean

setup: $(STAMP)

$(STAMP): pyproject.toml scripts/setup.sh
	bash scripts/setup.sh
	touch $(STAMP)

plan: $(STAMP)
	$(PY) -m mooring.plan $(SCENE) --json out/plan.json

test: $(STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) -m perception.bench $(SCENE)
	$(PY) -m planning.bench

clean:
	rm -rf out .pytest_cache
