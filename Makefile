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
BYTECODE := $(VENV)/.bytecode
WORK ?= work

help:
	@echo "make help   - this list"
	@echo "make install - create .venv and install ksb with its test and plot extras"
	@echo "make test   - install (if needed) and run the test suite"
	@echo "make demo   - install (if needed) and run the chain on the default config"
	@echo "make grid   - the paper's SkyMaker experiment: every field of PSFS x SHEARS x N"
	@echo "make table  - grid, then the shear table (table.md, table.csv, figures) of it"
	@echo "make table-pgsmooth - the table with ksb-shear --pg-smooth rg (P^g_smooth)"
	@echo "make table-metacal - the table with the calibrated estimate (= make table CALIB=metacal; RING=1 cancels the shape noise all cells share)"
	@echo "make slurm-grid - the grid and table as Slurm job arrays (rerun: only what did not finish)"
	@echo "make slurm-bias - make bias as a Slurm job array of shards, then the table (BIAS_SHARDS, BIAS_SHARD)"
	@echo "make gauss  - the Gaussian experiment of sect. 4 (GAUSS_N=75000, minutes)"
	@echo "make gauss-quick - the Gaussian experiment with 5000 galaxies (~25 s)"
	@echo "make bench  - speed benchmarks against GalSim hsm / sep (not in CI)"
	@echo "make bench-measure - ksb-measure vs GalSim hsm: speed and agreement"
	@echo "make bench-stuff - ksb-stuff counts and sizes vs Stuff and the paper, speed"
	@echo "make bench-findpeaks - ksb-findpeaks vs sep: time and completeness, 2048^2 field"
	@echo "make bench-chain - per-field cost of every grid step, the chain per field, 560-field projection"
	@echo "make bench-shear - m and c of ksb-shear on 2048^2 GalSim fields, 4 PSFs (not in CI)"
	@echo "make bench-skymaker - ksb-skymaker speed (2048^2 field), GalSim peer, the paper's table 2"
	@echo "make bench-scaling - wall time and peak memory of skymaker/findpeaks/measure, 1k^2-8k^2"
	@echo "make table-scaled - the table with the weights and P^g cut of configs/chain-iterate.yaml"
	@echo "make posdiff - the paper's fig. 10 (dpos per magnitude, five ways) from the grid"
	@echo "make validation - docs/validation-table.md: the table beside the paper's, checks"
	@echo "make bench-metacal - ksb-metacal galaxies/s on one core, GalSim peer"
	@echo "make bench-psfpix - ksb-psffit's pixel PSF model vs PSFEx, both vs the true PSF"
	@echo "make bias   - m, c, alpha of the paper's estimators and the calibrated ones, metacal and metadetect (BIAS_ARGS=...)"
	@echo "make clean  - remove $(WORK)/ (the demo, grids and benchmarks)"

ifdef NO_INSTALL
# a cluster task (make slurm-grid) uses the venv, never installs it
$(STAMP):
	@echo "make: $(VENV) is missing or out of date (pyproject.toml changed): run make install," \
	    "then submit again" >&2; exit 2
else
$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test,plot]'
	@rm -f $(VENV)/.installed-*
	@touch $@
endif

install: $(STAMP) $(BYTECODE)

# the package's bytecode, compiled once after each change of its sources: every
# tool of a grid is a new process, and where bytecode is not written
# (PYTHONDONTWRITEBYTECODE, a read-only checkout) each would compile ksb again
$(BYTECODE): $(wildcard ksb/*.py ksb/*/*.py) | $(STAMP)
	@$(PY) -m compileall -q ksb && touch $@

test: $(STAMP) $(BYTECODE)
	$(PY) -m pytest -q tests

# one field of the SkyMaker experiment (PSF_1, shear 2 = (0.03, 0.05) of
# Erben et al. 2001, table 3) through the whole chain, then a short report
DEMO := $(WORK)/demo
demo: $(STAMP) $(BYTECODE)
	$(MAKE) --no-print-directory grid GRID=$(DEMO) PSFS=1 SHEARS=2 N=1 RING=0
	@$(PY) bin/report.py $(DEMO)/psf1/s2/1 $(DEMO)/cat/s2/1/cat.fits

# each tool adds its bench-<tool> target here
bench: bench-measure bench-stuff bench-findpeaks bench-chain bench-shear bench-skymaker bench-scaling \
	bench-metacal bench-psfpix

# the per-field cost of every step of the grid (one core each), the analysis
# chain's seconds per field and the projected wall time of make -j2 table N=10
bench-chain: $(STAMP) $(BYTECODE)
	@mkdir -p $(WORK)/bench_chain
	$(PY) bin/bench_chain.py --workdir $(WORK)/bench_chain

# ksb-metacal: objects per second on one core, the GalSim peer (ngmix's recipe)
bench-metacal: $(STAMP) $(BYTECODE)
	$(PY) bin/bench_metacal.py

# ksb-psffit's pixel PSF model and PSFEx (Debian's psfex, source-extractor) on the
# same stars, both against GalSim's true PSF at the reserved stars (a minute or two)
bench-psfpix: $(STAMP) $(BYTECODE)
	@mkdir -p $(WORK)/bench_psfpix
	$(PY) bin/bench_psfpix.py --workdir $(WORK)/bench_psfpix \
	    --json $(WORK)/bench_psfpix/psfpix.json

# the shear-bias harness: +-g pairs of 2048^2 GalSim fields through the whole chain,
# m c alpha with bootstrap errors (hours at the defaults; BIAS_ARGS=--help)
# (BIAS_FIRST=K BIAS_COUNT=N: the shard of pairs K .. K + N - 1; BIAS_COMBINE=1:
# the table from every pair recorded: the tasks and the table job of make slurm-bias)
BIAS_ARGS ?=
BIAS_DIR ?= $(WORK)/bias
bias: $(STAMP) $(BYTECODE)
	@mkdir -p $(BIAS_DIR)
	$(PY) bin/bias.py --workdir $(BIAS_DIR) --json $(BIAS_DIR)/bias.json $(BIAS_ARGS) \
	    $(if $(BIAS_FIRST),--first-pair $(BIAS_FIRST) --pairs $(BIAS_COUNT)) \
	    $(if $(BIAS_COMBINE),--combine)

bench-measure: $(STAMP) $(BYTECODE)
	$(PY) bin/bench_measure.py

# ksb-stuff realism (counts, sizes vs Stuff and the paper) and speed
bench-stuff: $(STAMP) $(BYTECODE)
	$(PY) bin/bench_stuff.py

bench-findpeaks: $(STAMP) $(BYTECODE)
	@mkdir -p $(WORK)/bench_findpeaks
	$(PY) bin/bench_findpeaks.py --cache $(WORK)/bench_findpeaks

# ksb-skymaker: a 2048^2 field end to end (target <= 7 s), GalSim drawing the
# same galaxies, and the eight paper PSFs against table 2 of Erben et al. 2001
bench-skymaker: $(STAMP) $(BYTECODE)
	$(PY) bin/bench_skymaker.py

# time and peak memory of ksb-skymaker, ksb-findpeaks and ksb-measure, whole
# processes, on the paper's field at 1024^2 .. 8192^2 (a few minutes; not CI)
bench-scaling: $(STAMP) $(BYTECODE)
	@mkdir -p $(WORK)/bench_scaling
	$(PY) bin/bench_scaling.py --workdir $(WORK)/bench_scaling

# shear recovery (m, c) on 2048^2 GalSim fields, several PSFs (minutes; not CI)
bench-shear: $(STAMP) $(BYTECODE)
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
#
# Failures are isolated: a step that fails writes the field's failed.json
# (the tool, its exit status, its one-line error; KSB_FAILURE_FILE in
# ksb/cli/common.py), and make table makes every field it can (make -k),
# then the table from the fields that finished, saying which were left out
# and why (failures.csv).  The next make table retries the failed fields.
# THREADS=N: --threads N for every tool (default: the CPUs each may use).
# LOG=: the tools' timestamped start and end lines on stderr (default -q).
# make grid FIELD=psf<P>/s<K>/<I>: that one field (a cluster task's job).
N ?= 10
PSFS ?= 1 2 3 4 5 6 7 8
SHEARS ?= 1 2 3 4 5 6 7
RING ?= 0
NPIX ?= 2048
GRID ?= $(WORK)/grid$(if $(filter-out 2048,$(NPIX)),$(NPIX))
CHAIN := configs/chain.yaml
KSB = $(VENV)/bin/ksb
THREADS ?=
LOG ?= -q
# every tool's options for the grid: quiet or not, threads
_opts = $(LOG)$(if $(THREADS), --threads $(THREADS))
# before a step: clear its directory's failure record and name it for the tool
# (failed.json; failed_TAG.json for a ksb-shear variant)
_record = $(@D)/failed$(addprefix _,$(call _tag,$*)).json
_step = rm -f $(_record); KSB_FAILURE_FILE=$(_record)
_first = $(word 1,$(subst /, ,$(1)))
_empty :=
_space := $(_empty) $(_empty)
_rest = $(subst $(_space),/,$(wordlist 2,9,$(subst /, ,$(1))))
_reals := $(shell seq 1 $(N)) $(if $(filter 1,$(RING)),$(addsuffix r,$(shell seq 1 $(N))))
ALL_FIELDS := $(foreach p,$(PSFS),$(foreach k,$(SHEARS),$(foreach i,$(_reals),$(GRID)/psf$(p)/s$(k)/$(i))))
FIELDS := $(if $(FIELD),$(GRID)/$(FIELD),$(ALL_FIELDS))
GRID_JSON := $(addsuffix /shear.json,$(FIELDS))
# every product is named, so none is an intermediate that make would skip
GRID_FILES := $(foreach f,$(FIELDS),$(addprefix $(f)/,image.fits peaks.fits shapes.fits \
	psf.fits shear.json))

# ksb-shear variants: make table-TAG runs ksb-shear with SHEAR_ARGS_TAG on
# every field's shapes and PSF model (shear_TAG.fits and .json beside shear.*)
# and makes table_TAG.md, table_TAG.csv, cells_TAG.csv and the figures from
# them.  make table is the chain's own shear.json (no tag, no extra options).
TAGS := pgsmooth scaled metacal
# the paper's P^g_smooth (Erben et al. 2001, sect. 4.1)
SHEAR_ARGS_pgsmooth := --pg-smooth rg
# the weights and P^g cut of the chain before make posdiff (configs/chain-iterate.yaml)
SHEAR_ARGS_scaled := --knn-scale spread --snr-axis log --pg-min 0
# the calibrated estimate, on ksb-metacal's mcal.fits: make table CALIB=metacal
# (the paper's strong shears, |g| up to 0.3, need the response about the shear itself:
# the isotropic form, exact there; the linear R^-1 <chi> is high by 5-20 %)
SHEAR_ARGS_metacal := --calibration metacal --mcal-response isotropic
CALIB ?=
_calib := $(if $(CALIB),-$(CALIB))
_shapes = $(if $(filter metacal,$(call _tag,$(1))),mcal.fits,shapes.fits)
TABLES := $(GRID)/table.md $(foreach t,$(TAGS),$(GRID)/table_$(t).md)
VARIANT_JSON := $(foreach t,$(TAGS),$(addsuffix /shear_$(t).json,$(FIELDS)))
# the tag of a field's shear[_TAG].json, given without .json: "" or TAG
_tag = $(patsubst shear_%,%,$(filter shear_%,$(notdir $(1))))
SKYTABLE := bin/skytable.py ksb/cli/skytable.py ksb/experiments/skytable.py

grid: $(GRID_FILES)
$(addprefix grid-,$(TAGS)): grid-%: $(addsuffix /shear_%.json,$(FIELDS))

# make table[-TAG]: every field that can be made (make -k: a failing field is
# recorded and skipped), then, in a second make that sees which fields
# finished, the table from them.  make's own failure (status 2) lets the
# table be written; an interrupt stops here.
table $(addprefix table-,$(TAGS)): table%: | $(STAMP) $(BYTECODE)
	+@$(MAKE) --no-print-directory -k grid$(or $*,$(_calib)) || [ $$? -eq 2 ]
	+@$(MAKE) --no-print-directory $(GRID)/table$(subst -,_,$(or $*,$(_calib))).md

$(GRID)/.started:
	@mkdir -p $(@D) && date +%s > $@

# catalogue K/I: shear K from ksb/paper.py, seed I (the ring twin Ir has the
# same seed, turned by 90 deg).  With NO_CATALOGUES=1 (a cluster's field
# task) a catalogue is never made, only used: their own tasks made them first,
# so that no two tasks write one.
ifdef NO_CATALOGUES
$(GRID)/cat/s%/cat.fits:
	@echo "make: $@: missing (its catalogue task failed?); a field task makes none" >&2; exit 2
else
$(GRID)/cat/s%/cat.fits: configs/stuff.yaml | $(STAMP) $(GRID)/.started
	@mkdir -p $(@D)
	@k=$(call _first,$*); i=$(word 2,$(subst /, ,$*)); g=$$($(PY) -m ksb.paper shear $$k); \
	set -- $$g; rot=0; case $$i in *r) rot=90; i=$${i%r};; esac; \
	$(_step) $(KSB)-stuff -c $< -o $@ $(_opts) --seed $$i --g1 $$1 --g2 $$2 --rotate $$rot \
	    --nx $(NPIX) --ny $(NPIX)
endif

.SECONDEXPANSION:
# image P/K/I: seed 100000 P + 1000 K + I (+ 500 for the ring twin)
$(GRID)/psf%/image.fits: $$(GRID)/cat/$$(call _rest,$$*)/cat.fits \
		configs/psf/psf$$(call _first,$$*).yaml configs/skymaker.yaml | $(STAMP)
	@mkdir -p $(@D)
	@set -- $(subst /, ,$*); p=$$1; k=$${2#s}; i=$$3; off=0; \
	case $$i in *r) off=500; i=$${i%r};; esac; \
	$(_step) $(KSB)-skymaker $< -c configs/skymaker.yaml -c configs/psf/psf$$p.yaml -o $@ $(_opts) \
	    --nx $(NPIX) --ny $(NPIX) \
	    --seed $$((100000 * p + 1000 * k + i + off))

$(GRID)/psf%/peaks.fits: $(GRID)/psf%/image.fits $(CHAIN)
	$(_step) $(KSB)-findpeaks $< -o $@ -c $(CHAIN) $(_opts)

$(GRID)/psf%/shapes.fits: $(GRID)/psf%/image.fits $(GRID)/psf%/peaks.fits $(CHAIN)
	$(_step) $(KSB)-measure $(word 1,$^) $(word 2,$^) -o $@ -c $(CHAIN) $(_opts)

$(GRID)/psf%/psf.fits: $(GRID)/psf%/shapes.fits $(GRID)/psf%/image.fits $(CHAIN)
	$(_step) $(KSB)-psffit $(word 1,$^) $(word 2,$^) -o $@ -c $(CHAIN) $(_opts)

# the five metacalibration catalogues of a field (ksb-metacal; seeded); ksb-stuff
# shears the galaxies' shapes, not their positions, so the sheared catalogues keep
# the unsheared frame (--positions fixed): the neighbour and border cuts must not
# respond to a shear that did not move the galaxies
$(GRID)/psf%/mcal.fits: $(GRID)/psf%/image.fits $(GRID)/psf%/shapes.fits $(GRID)/psf%/psf.fits \
		$(CHAIN)
	$(_step) $(KSB)-metacal $(word 1,$^) $(word 2,$^) $(word 3,$^) -o $@ -c $(CHAIN) $(_opts) \
	    --seed 1 --positions fixed

# shear.json, or shear_TAG.json of a variant (on mcal.fits for metacal): ksb-shear
# writes the JSON summary itself (--json), atomically and together with the FITS,
# so that no fixed temporary name is shared by two makes running at once
$(GRID_JSON) $(VARIANT_JSON): %.json: $$(@D)/$$(call _shapes,$$*) $$(@D)/psf.fits $(CHAIN)
	$(_step) $(KSB)-shear $(word 1,$^) $(word 2,$^) -o $*.fits --json $@ -c $(CHAIN) \
	    $(_opts) --seed 1 $(SHEAR_ARGS_$(call _tag,$*)) > /dev/null
	$(if $(call _tag,$*),,@$(PY) bin/gridprogress.py $(GRID) $(words $(ALL_FIELDS)))

# table.md, or table_TAG.md (stem _TAG), from the fields that finished and
# the failure records of those that did not: remade when a field finishes
# (its shear_TAG.fits, written with shear_TAG.json: a file no rule makes, so
# that this make never remakes a field) or fails
_finished = $(wildcard $(addsuffix /shear$(1).fits,$(ALL_FIELDS)) \
	$(addsuffix /failed$(1).json,$(ALL_FIELDS)) $(addsuffix /failed.json,$(ALL_FIELDS)) \
	$(GRID)/cat/*/*/failed.json)
$(TABLES): $(GRID)/table%.md: $$(call _finished,$$*) $(SKYTABLE)
	$(PY) bin/skytable.py $(GRID) -o $@ $(if $*,--tag $(*:_%=%)) --psfs "$(PSFS)" \
	    --shears "$(SHEARS)" --reals "$(_reals)" --skip-failed

# make slurm-grid: the same grid on a Slurm cluster (README, "On a cluster"):
# an array of catalogue tasks, then an array of field tasks (each make grid
# FIELD=..., ksb/experiments/slurm.py), then the table job, each after the one
# before.  Submit it again to run only the fields that did not finish.
# SLURM_CPUS: CPUs (threads) per task; SLURM_THROTTLE=K: at most K tasks at
# once; SLURM_ARGS: further sbatch options (--partition=... --time=...);
# SLURM_SUBMIT: further slurmgrid options (--all, --dry-run, --max-array N).
SLURM_CPUS ?= 1
SLURM_THROTTLE ?= 0
SLURM_ARGS ?=
SLURM_SUBMIT ?=
_grid_vars = GRID='$(GRID)' PSFS='$(PSFS)' SHEARS='$(SHEARS)' N='$(N)' RING='$(RING)' \
	NPIX='$(NPIX)' VENV='$(VENV)'
slurm-grid: $(STAMP) $(BYTECODE)
	@mkdir -p $(GRID)
	$(PY) bin/slurmgrid.py $(GRID) --psfs "$(PSFS)" --shears "$(SHEARS)" --reals "$(_reals)" \
	    --cpus $(SLURM_CPUS) --throttle $(SLURM_THROTTLE) --sbatch-args "$(SLURM_ARGS)" \
	    --repo "$(CURDIR)" --make-vars "$(_grid_vars)" $(SLURM_SUBMIT)

# make slurm-bias: make bias on a Slurm cluster, in BIAS_DIR: an array of BIAS_SHARDS
# tasks of BIAS_SHARD pairs each (task j: pairs j BIAS_SHARD .. (j + 1) BIAS_SHARD - 1
# of every family, BIAS_ARGS as for make bias), then the table job (--combine).
# Submit it again to run only the shards whose pairs are not all recorded.
# BIAS_ARGS goes to the tasks in single quotes: quote inside it with double ones.
BIAS_SHARDS ?= 100
BIAS_SHARD ?= 10
slurm-bias: $(STAMP) $(BYTECODE)
	@mkdir -p $(BIAS_DIR)
	$(PY) bin/slurmbias.py $(BIAS_DIR) --shards $(BIAS_SHARDS) --shard $(BIAS_SHARD) \
	    --bias-args '$(BIAS_ARGS)' --cpus $(SLURM_CPUS) --throttle $(SLURM_THROTTLE) \
	    --sbatch-args "$(SLURM_ARGS)" --repo "$(CURDIR)" --make-vars "VENV='$(VENV)'" \
	    $(SLURM_SUBMIT)

# make posdiff: the paper's fig. 10 (the peak-to-centroid offset dpos of
# step 3 (4), measured several ways on the same peaks) from the fields
# POSDIFF_PSFS x POSDIFF_SHEARS x the grid's images -> $(GRID)/posdiff.{md,csv,png}
POSDIFF_PSFS ?= 1
POSDIFF_SHEARS ?= 1
POSDIFF_FIELDS := $(foreach p,$(POSDIFF_PSFS),$(foreach k,$(POSDIFF_SHEARS),$(foreach \
	i,$(_reals),$(GRID)/psf$(p)/s$(k)/$(i))))
posdiff: $(GRID)/posdiff.md
$(GRID)/posdiff.md: $(addsuffix /peaks.fits,$(POSDIFF_FIELDS)) bin/posdiff.py \
		ksb/experiments/posdiff.py
	$(PY) bin/posdiff.py $(GRID) -o $@ --psfs "$(POSDIFF_PSFS)" --shears "$(POSDIFF_SHEARS)" \
	    --reals "$(_reals)" -q

# make validation: docs/validation-table.md, the table beside the paper's with a
# bootstrap error on every cell and the acceptance checks, and its figures in
# docs/validation/ (the N = 10 run there: make -j2 validation N=10, ~35 min on 2 cores)
# (from the fields that finished, as make table; the page lists the others)
VALIDATION ?= docs/validation-table.md
validation: | $(STAMP) $(BYTECODE)
	+@$(MAKE) --no-print-directory table
	+@$(MAKE) --no-print-directory posdiff
	@mkdir -p $(dir $(VALIDATION))
	$(PY) bin/validation.py $(GRID) -o $(VALIDATION) --psfs "$(PSFS)" --shears "$(SHEARS)" \
	    --reals "$(_reals)" --commit "$$(git describe --always --dirty)" \
	    --command "make validation N=$(N) RING=$(RING) PSFS='$(PSFS)' SHEARS='$(SHEARS)'"

.PRECIOUS: $(GRID)/cat/s%/cat.fits $(GRID)/psf%/image.fits $(GRID)/psf%/peaks.fits \
	$(GRID)/psf%/shapes.fits $(GRID)/psf%/psf.fits $(GRID)/psf%/mcal.fits

.PHONY: grid table $(addprefix table-,$(TAGS)) $(addprefix grid-,$(TAGS)) slurm-grid slurm-bias posdiff \
	validation

# ---- gauss: the Gaussian experiment (Erben et al. 2001, sect. 4) ----
# make gauss [GAUSS_N=75000] [GAUSS_NBOOT=200] [GAUSS_SEED=1] [GAUSS_ARGS=...]
#   -> $(GAUSS_DIR)/summary.md, *.csv, *.md, *.png   (~3-4 min at the paper's size)
# make gauss-quick: 5000 galaxies, 50 bootstraps (~25 s) into $(WORK)/gauss_quick
GAUSS_N ?= 75000
GAUSS_NBOOT ?= 200
GAUSS_SEED ?= 1
GAUSS_DIR ?= $(WORK)/gauss
GAUSS_ARGS ?=

gauss: $(STAMP) $(BYTECODE)
	@mkdir -p $(GAUSS_DIR)
	$(PY) bin/gauss_experiment.py --n $(GAUSS_N) --nboot $(GAUSS_NBOOT) --seed $(GAUSS_SEED) \
	    --stuff-config configs/stuff.yaml --outdir $(GAUSS_DIR) $(GAUSS_ARGS)

gauss-quick: $(STAMP) $(BYTECODE)
	$(MAKE) gauss GAUSS_N=5000 GAUSS_NBOOT=50 GAUSS_DIR=$(WORK)/gauss_quick

.PHONY: gauss gauss-quick
# ---- end gauss ----

clean:
	rm -rf $(WORK)

.PHONY: help install test demo bench bench-measure bench-stuff bench-findpeaks bench-chain \
	bench-shear bench-skymaker bench-metacal bench-psfpix bias clean
