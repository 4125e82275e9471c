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
	@echo "make bench-skymaker - ksb-skymaker speed (2048^2 field), GalSim peer, table psfanisotab"
	@echo "make bench-metacal - ksb-metacal galaxies/s on one core, GalSim peer"
	@echo "make bias   - m, c, alpha of the paper's estimators and the calibrated one (BIAS_ARGS=...)"
	@echo "make table CALIB=metacal - the paper's grid with ksb-shear --calibration metacal"

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test,plot]'
	@rm -f $(VENV)/.installed-*
	@touch $@

install: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q tests

# one field of the SkyMaker experiment (PSF_1, shear 2 = (0.03, 0.05) of
# Erben et al. 2001, table 3) through the whole chain, then a short report
DEMO := $(WORK)/demo
demo: $(STAMP)
	$(MAKE) --no-print-directory grid GRID=$(DEMO) PSFS=1 SHEARS=2 N=1 RING=0
	@$(PY) bin/report.py $(DEMO)/psf1/s2/1 $(DEMO)/cat/s2/1/cat.fits

# each tool adds its bench-<tool> target here
bench: bench-measure bench-stuff bench-findpeaks bench-shear bench-skymaker bench-metacal

bench-measure: $(STAMP)
	$(PY) bin/bench_measure.py

# ksb-stuff realism (counts, sizes vs Stuff and the paper) and speed
bench-stuff: $(STAMP)
	$(PY) bin/bench_stuff.py

bench-findpeaks: $(STAMP)
	@mkdir -p $(WORK)/bench_findpeaks
	$(PY) bin/bench_findpeaks.py --cache $(WORK)/bench_findpeaks

# ksb-skymaker: a 2048^2 field end to end (target <= 7 s), GalSim drawing the
# same galaxies, and the eight paper PSFs against table psfanisotab
bench-skymaker: $(STAMP)
	$(PY) bin/bench_skymaker.py

# ksb-metacal: objects per second on one core, the GalSim peer (ngmix's recipe)
bench-metacal: $(STAMP)
	$(PY) bin/bench_metacal.py

# the shear-bias harness: +-g pairs of blended 2048^2 GalSim fields through the whole
# chain, m c alpha with bootstrap errors (hours at the defaults; BIAS_ARGS=--help)
BIAS_ARGS ?=
bias: $(STAMP)
	@mkdir -p $(WORK)/bias
	$(PY) bin/bias.py --workdir $(WORK)/bias --json $(WORK)/bias/bias.json $(BIAS_ARGS)

# shear recovery (m, c) on 2048^2 GalSim fields, several PSFs (minutes; not CI)
bench-shear: $(STAMP)
	@mkdir -p $(WORK)/bench_shear
	$(PY) bin/bench_shear.py --findpeaks --workdir $(WORK)/bench_shear --json $(WORK)/bench_shear/paper.json
	$(PY) bin/bench_shear.py --findpeaks --shears small --workdir $(WORK)/bench_shear \
	    --json $(WORK)/bench_shear/small.json

# ---------------------------------------------------------------------------
# The paper's SkyMaker experiment (sect. 6): make grid, make table.
#
# A field is a directory $(GRID)/psf<P>/s<K>/<I>/ holding image.fits,
# peaks.fits, shapes.fits, psf.fits, shear.fits and shear.json, made from the
# catalogue $(GRID)/cat/s<K>/<I>/cat.fits, which all PSFs share (the same
# galaxies under every PSF).  P = 1..8 (configs/psf/psfP.yaml), K = 1..7 (the
# shears of Erben et al. 2001, table 3, from ksb/paper.py: ksb-stuff writes
# the shear into the catalogue's header, where make table reads it back),
# I = 1..N; with RING=1 also <I>r, the same catalogue with every galaxy turned
# by 90 degrees (a ring pair: shape noise cancels).  Every file depends on its
# inputs and its config, so `make -j2 grid` runs fields in parallel, and an
# interrupted run resumes where it stopped with identical results (every step
# is seeded).
N ?= 10
PSFS ?= 1 2 3 4 5 6 7 8
SHEARS ?= 1 2 3 4 5 6 7
RING ?= 0
NPIX ?= 2048
GRID ?= $(WORK)/grid$(if $(filter-out 2048,$(NPIX)),$(NPIX))
CHAIN := configs/chain.yaml
KSB = $(VENV)/bin/ksb
_first = $(word 1,$(subst /, ,$(1)))
_empty :=
_space := $(_empty) $(_empty)
_rest = $(subst $(_space),/,$(wordlist 2,9,$(subst /, ,$(1))))
_reals := $(shell seq 1 $(N)) $(if $(filter 1,$(RING)),$(addsuffix r,$(shell seq 1 $(N))))
FIELDS := $(foreach p,$(PSFS),$(foreach k,$(SHEARS),$(foreach i,$(_reals),$(GRID)/psf$(p)/s$(k)/$(i))))
GRID_JSON := $(addsuffix /shear.json,$(FIELDS))
# every product is named, so none is an intermediate that make would skip
GRID_FILES := $(foreach f,$(FIELDS),$(addprefix $(f)/,image.fits peaks.fits shapes.fits \
	psf.fits shear.json))

# ksb-shear variants: make table-TAG runs ksb-shear with SHEAR_ARGS_TAG on
# every field's shapes and PSF model (shear_TAG.fits and .json beside shear.*)
# and makes table_TAG.md, table_TAG.csv, cells_TAG.csv and the figures from
# them.  make table is the chain's own shear.json (no tag, no extra options).
TAGS := pgsmooth metacal
# the paper's P^g_smooth (Erben et al. 2001, sect. 4.1)
SHEAR_ARGS_pgsmooth := --pg-smooth rg
# the calibrated estimate: ksb-shear --calibration metacal on ksb-metacal's mcal.fits
# (make table CALIB=metacal is make table-metacal)
SHEAR_ARGS_metacal := --calibration metacal
CALIB ?=
_shapes = $(if $(filter metacal,$(call _tag,$(1))),mcal.fits,shapes.fits)
TABLES := $(GRID)/table.md $(foreach t,$(TAGS),$(GRID)/table_$(t).md)
VARIANT_JSON := $(foreach t,$(TAGS),$(addsuffix /shear_$(t).json,$(FIELDS)))
# the tag of a field's shear[_TAG].json, given without .json: "" or TAG
_tag = $(patsubst shear_%,%,$(filter shear_%,$(notdir $(1))))
SKYTABLE := bin/skytable.py ksb/cli/skytable.py ksb/experiments/skytable.py

grid: $(GRID_FILES)

table: $(GRID)/table$(if $(CALIB),_$(CALIB)).md
$(addprefix table-,$(TAGS)): table-%: $(GRID)/table_%.md

$(GRID)/.started:
	@mkdir -p $(@D) && date +%s > $@

# catalogue K/I: shear K from ksb/paper.py, seed I (the ring twin Ir has the
# same seed, turned by 90 deg)
$(GRID)/cat/s%/cat.fits: configs/stuff.yaml | $(STAMP) $(GRID)/.started
	@mkdir -p $(@D)
	@k=$(call _first,$*); i=$(word 2,$(subst /, ,$*)); g=$$($(PY) -m ksb.paper shear $$k); \
	set -- $$g; rot=0; case $$i in *r) rot=90; i=$${i%r};; esac; \
	$(KSB)-stuff -c $< -o $@ -q --seed $$i --g1 $$1 --g2 $$2 --rotate $$rot --nx $(NPIX) --ny $(NPIX)

.SECONDEXPANSION:
# image P/K/I: seed 100000 P + 1000 K + I (+ 500 for the ring twin)
$(GRID)/psf%/image.fits: $$(GRID)/cat/$$(call _rest,$$*)/cat.fits \
		configs/psf/psf$$(call _first,$$*).yaml configs/skymaker.yaml | $(STAMP)
	@mkdir -p $(@D)
	@set -- $(subst /, ,$*); p=$$1; k=$${2#s}; i=$$3; off=0; \
	case $$i in *r) off=500; i=$${i%r};; esac; \
	$(KSB)-skymaker $< -c configs/skymaker.yaml -c configs/psf/psf$$p.yaml -o $@ -q \
	    --nx $(NPIX) --ny $(NPIX) \
	    --seed $$((100000 * p + 1000 * k + i + off))

$(GRID)/psf%/peaks.fits: $(GRID)/psf%/image.fits $(CHAIN)
	$(KSB)-findpeaks $< -o $@ -c $(CHAIN) -q

$(GRID)/psf%/shapes.fits: $(GRID)/psf%/image.fits $(GRID)/psf%/peaks.fits $(CHAIN)
	$(KSB)-measure $(word 1,$^) $(word 2,$^) -o $@ -c $(CHAIN) -q

$(GRID)/psf%/psf.fits: $(GRID)/psf%/shapes.fits $(GRID)/psf%/image.fits $(CHAIN)
	$(KSB)-psffit $(word 1,$^) $(word 2,$^) -o $@ -c $(CHAIN) -q

# the five metacalibration catalogues of a field (ksb-metacal; seeded)
$(GRID)/psf%/mcal.fits: $(GRID)/psf%/image.fits $(GRID)/psf%/shapes.fits $(GRID)/psf%/psf.fits \
		$(CHAIN)
	$(KSB)-metacal $(word 1,$^) $(word 2,$^) $(word 3,$^) -o $@ -c $(CHAIN) -q --seed 1

# shear.json, or shear_TAG.json of a variant; the JSON summary is written to a
# temporary file and renamed, like the FITS
$(GRID_JSON) $(VARIANT_JSON): %.json: $$(@D)/$$(call _shapes,$$*) $$(@D)/psf.fits $(CHAIN)
	$(KSB)-shear $(word 1,$^) $(word 2,$^) -o $*.fits -c $(CHAIN) -q \
	    --seed 1 $(SHEAR_ARGS_$(call _tag,$*)) > $@.tmp && mv $@.tmp $@
	$(if $(call _tag,$*),,@$(PY) bin/gridprogress.py $(GRID) $(words $(GRID_JSON)))

# table.md, or table_TAG.md (stem _TAG) from the fields' shear_TAG.json
$(TABLES): $(GRID)/table%.md: $(GRID_FILES) $$(addsuffix /shear$$*.json,$$(FIELDS)) $(SKYTABLE)
	$(PY) bin/skytable.py $(GRID) -o $@ $(if $*,--tag $(*:_%=%)) --psfs "$(PSFS)" \
	    --shears "$(SHEARS)" --reals "$(_reals)"

.PRECIOUS: $(GRID)/cat/s%/cat.fits $(GRID)/psf%/image.fits $(GRID)/psf%/peaks.fits \
	$(GRID)/psf%/shapes.fits $(GRID)/psf%/psf.fits $(GRID)/psf%/mcal.fits

.PHONY: grid table $(addprefix table-,$(TAGS))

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

.PHONY: help install test demo bench bench-measure bench-stuff bench-findpeaks bench-shear bench-skymaker bench-metacal bias clean
