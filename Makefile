# ksb: make test | make demo | make bench
# Every target installs the virtual environment first when it is missing.
SHELL := bash
.SHELLFLAGS := -eu -o pipefail -c
.DELETE_ON_ERROR:
.DEFAULT_GOAL := help

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-$(shell cat pyproject.toml | cksum | cut -d' ' -f1)
WORK ?= work

help:
	@echo "make test   - install (if needed) and run the test suite"
	@echo "make demo   - install (if needed) and run the chain on the default config"
	@echo "make bench  - speed benchmarks against GalSim hsm / sep (not in CI)"
	@echo "make bench-skymaker - ksb-skymaker speed (2048^2 field), GalSim peer, table psfanisotab"

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test,plot]'
	@rm -f $(VENV)/.installed-*
	@touch $@

install: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q tests

demo: $(STAMP)
	@mkdir -p $(WORK)/demo
	$(PY) bin/demo.py --workdir $(WORK)/demo

# each tool adds its bench-<tool> target here
bench: bench-measure bench-skymaker

bench-measure: $(STAMP)
	$(PY) bin/bench_measure.py

# ksb-skymaker: a 2048^2 field end to end (target <= 7 s), GalSim drawing the
# same galaxies, and the eight paper PSFs against table psfanisotab
bench-skymaker: $(STAMP)
	$(PY) bin/bench_skymaker.py

clean:
	rm -rf $(WORK)

.PHONY: help install test demo bench bench-measure bench-skymaker clean
