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
	@echo "make bench-stuff - ksb-stuff counts and sizes vs Stuff and the paper, speed"
	@echo "make bench-findpeaks - ksb-findpeaks vs sep: time and completeness, 2048^2 field"
	@echo "make bench-shear - m and c of ksb-shear on 2048^2 GalSim fields, 4 PSFs (not in CI)"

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
bench: bench-measure bench-stuff bench-findpeaks bench-shear

bench-measure: $(STAMP)
	$(PY) bin/bench_measure.py

# ksb-stuff realism (counts, sizes vs Stuff and the paper) and speed
bench-stuff: $(STAMP)
	$(PY) bin/bench_stuff.py

bench-findpeaks: $(STAMP)
	@mkdir -p $(WORK)/bench_findpeaks
	$(PY) bin/bench_findpeaks.py --cache $(WORK)/bench_findpeaks

# shear recovery (m, c) on 2048^2 GalSim fields, several PSFs (minutes; not CI)
bench-shear: $(STAMP)
	@mkdir -p $(WORK)/bench_shear
	$(PY) bin/bench_shear.py --workdir $(WORK)/bench_shear --json $(WORK)/bench_shear/paper.json
	$(PY) bin/bench_shear.py --shears small --workdir $(WORK)/bench_shear \
	    --json $(WORK)/bench_shear/small.json

# ---- gauss: the Gaussian experiment (Erben et al. 2001, sect. 4, numericsection) ----
# make gauss [GAUSS_N=75000] [GAUSS_NBOOT=200] [GAUSS_SEED=1] [GAUSS_ARGS=...]
#   -> $(GAUSS_DIR)/summary.md, *.csv, *.md, *.png   (~3-4 min at the paper's size)
# make gauss-quick: 5000 galaxies, 50 bootstraps (~25 s) into $(WORK)/gauss_quick
GAUSS_N ?= 75000
GAUSS_NBOOT ?= 200
GAUSS_SEED ?= 1
GAUSS_DIR ?= $(WORK)/gauss
GAUSS_ARGS ?=

gauss: $(STAMP)
	@mkdir -p $(GAUSS_DIR)
	$(PY) bin/gauss_experiment.py --n $(GAUSS_N) --nboot $(GAUSS_NBOOT) --seed $(GAUSS_SEED) \
	    --stuff-config configs/stuff.yaml --outdir $(GAUSS_DIR) $(GAUSS_ARGS)

gauss-quick: $(STAMP)
	$(MAKE) gauss GAUSS_N=5000 GAUSS_NBOOT=50 GAUSS_DIR=$(WORK)/gauss_quick

.PHONY: gauss gauss-quick
# ---- end gauss ----

clean:
	rm -rf $(WORK)

.PHONY: help install test demo bench bench-measure bench-stuff bench-findpeaks bench-shear clean
