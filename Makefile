# Every target sets itself up on a fresh machine: it creates .venv if missing and installs
# the package with its dev, dask and docs extras, then acts.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup test test-all test-slow docs lint reproduce reproduce-ci terrains bench bench-quick worlds worlds-sweep worlds-dsp-safe robustness clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev,dask,docs]'
	touch $(STAMP)

setup: $(STAMP)

# The suite in one process per core (pytest-xdist), each test file whole in one worker (its
# module fixtures built once), the tests not marked slow: under 10 min on this 2-core machine.
test: $(STAMP)
	$(BIN)/python -m pytest -n auto --dist loadfile -m "not slow"

# Everything, the slow tests too (closed-loop runs, sweeps, the bench, the conformance battery on
# every built-in, the example plugin installed and run, SIGKILL of sweeps, fatrop runs).
test-all: $(STAMP)
	$(BIN)/python -m pytest -n auto --dist loadfile

# The slow tests alone (marked slow; CI runs them after make test).
test-slow: $(STAMP)
	$(BIN)/python -m pytest -n auto --dist loadfile -m slow

# The documentation site (docs/, mkdocs.yml) built into site/ (ignored); --strict fails on a
# broken link, a missing page or a docstring mkdocstrings cannot read.
docs: $(STAMP)
	$(BIN)/mkdocs build --strict --site-dir site

lint: $(STAMP)
	$(BIN)/ruff check neuroplan tests
	$(BIN)/lint-imports pyproject.toml --no-logo

terrains: $(STAMP)
	@mkdir -p results/terrains
	@for t in a b c d e; do for v in uwv asv; do \
	  $(BIN)/neuroplan terrain $$t --vehicle $$v --out results/terrains/$$t-$$v.png || exit 1; \
	done; done
	@echo "terrain figures in results/terrains/"

# The main job: the paper's experiment (configs/paper.yaml) recomputed on all cores (about
# 7 min on 2 cores, loaded), every run verified (DSP's bound violations and missed goals are results,
# reported; a crash, a missing case or a failed check stops it), then Figs. 1-10 and Table I
# redrawn from the saved run folders, two runs animated and the HTML report written.
reproduce: $(STAMP)
	$(BIN)/neuroplan run configs/paper.yaml --force --prune
	$(BIN)/neuroplan verify results/paper
	$(BIN)/neuroplan plot results/paper
	@for d in results/paper/a-uwv-ndp-s0-* results/paper/d-asv-ndp-s0-*; do $(BIN)/neuroplan animate $$d || exit 1; done
	$(BIN)/neuroplan report results/paper
	@echo "figures: results/paper/figures/ (fig01.png ... fig10.png, table1.csv); page: results/paper/report.html"

# CI's check that the pipeline reproduces: a reduced paper experiment (terrains a and d,
# both vehicles, start 0, NDP and DSP), every run verified, all ten figures drawn (the
# terrains and starts the reduced grid leaves out are noted in Figs. 5 and 10).
reproduce-ci: $(STAMP)
	$(BIN)/neuroplan run configs/paper-ci.yaml --force --prune
	$(BIN)/neuroplan verify results/paper-ci
	$(BIN)/neuroplan plot results/paper-ci --allow-missing
	@echo "figures: results/paper-ci/figures/"

# Performance (issues #7, #14): CNO against warm-started IPOPT (with the previous solve's
# multipliers where the bank has them), 10-start IPOPT and SLSQP on the bank of recorded horizon
# problems (results/bench/bank.npz: 80 problems and a hard set of 48, recorded on first use or
# when the problem's layout changed), one feasibility tolerance (1e-6) for every solver, scaling
# in K and M, end-to-end NDP runs; writes results/bench/ (about 20 min on 2 cores, more on a
# first run while the functions compile). Run it on an idle machine.
bench: $(STAMP)
	$(BIN)/neuroplan bench

# A smoke test of the same pipeline on 8 problems (results/bench-quick/, not committed).
bench-quick: $(STAMP)
	$(BIN)/neuroplan bench --quick

# Issue 18: the 100 generated worlds of terrains/worlds/ (committed; this writes the same bytes
# again unless the generator or the geometry defaults changed; about 1 min) ...
worlds: $(STAMP)
	$(BIN)/neuroplan worlds --n 100 --seed 1 --out terrains/worlds --force

# ... and NDP, IPOPT, FATROP and DSP on them for both vehicles (configs/worlds-sweep.yaml, 800 cases:
# hours on 2 cores; resumable, run it again to continue), then the summary in
# results/worlds-sweep/worlds-summary/. WORLDS_EXECUTOR=dask runs it on a local Dask cluster.
# Measured (600 cases, before FATROP joined): 22.8 min on this 2-core machine with the compiled
# functions cached.
WORLDS_EXECUTOR ?= process
worlds-sweep: $(STAMP)
	$(BIN)/neuroplan sweep configs/worlds-sweep.yaml --executor $(WORLDS_EXECUTOR) $(if $(filter dask,$(WORLDS_EXECUTOR)),--dask-local 2,)
	$(BIN)/neuroplan worlds-summary results/worlds-sweep
	$(BIN)/neuroplan verify results/worlds-sweep/*-ndp-* results/worlds-sweep/*-ipopt-* results/worlds-sweep/*-fatrop-* > results/worlds-sweep/worlds-summary/verify-ndp-ipopt.txt
	@# DSP promises no bounds, and a DSP run that collides fails verification (SPEC §5): its verdicts are results, listed, not a failed target
	-$(BIN)/neuroplan verify results/worlds-sweep/*-dsp-* > results/worlds-sweep/worlds-summary/verify-dsp.txt

# ... and DSP with dsp.safe_stop on the same worlds (configs/worlds-dsp-safe.yaml, 200 cases)
worlds-dsp-safe: $(STAMP)
	$(BIN)/neuroplan sweep configs/worlds-dsp-safe.yaml --executor $(WORLDS_EXECUTOR) $(if $(filter dask,$(WORLDS_EXECUTOR)),--dask-local 2,)
	$(BIN)/neuroplan worlds-summary results/worlds-dsp-safe
	-$(BIN)/neuroplan verify results/worlds-dsp-safe/*-dsp-* > results/worlds-dsp-safe/worlds-summary/verify-dsp.txt

# Issue 37: robustness sweeps (configs/robustness/*.yaml on configs/robustness.yaml: terrains
# (a)-(e), start 0, NDP, IPOPT and DSP, Tp 120 s) over one disturbance of the plant each: the
# ASV's current (0-0.05 m/s), mismatch of the masses (0.8-1.2, each vehicle), position noise
# (0-5 cm, both vehicles), the UWV's wheel slip (0-20 %); 300 cases. Every run verified against
# its plant (a collision under disturbance is a result, reported), then per disturbance
# results/robustness/<name>/robustness.csv, figures/robustness.png and report.html.
# Resumable (run it again to continue). Measured on this 2-core machine shared with other jobs
# (2026-12-21): slip 8 min, the current about 50 min (a run that stalls lasts its whole Tp,
# about 200 s of wall time), mismatch-uwv 12 min; hours in all.
ROBUSTNESS := slip current mismatch-uwv noise mismatch-asv
robustness: $(STAMP)
	@for s in $(ROBUSTNESS); do $(BIN)/neuroplan sweep configs/robustness/$$s.yaml || exit 1; done
	@for s in $(ROBUSTNESS); do $(BIN)/neuroplan verify results/robustness/$$s > results/robustness/$$s/verify.txt || { tail -5 results/robustness/$$s/verify.txt; exit 1; }; tail -1 results/robustness/$$s/verify.txt; done
	$(BIN)/neuroplan robustness $(addprefix results/robustness/,$(ROBUSTNESS))
	@for s in $(ROBUSTNESS); do $(BIN)/neuroplan report results/robustness/$$s || exit 1; done
	@echo "figures: results/robustness/*/figures/robustness.png; pages: results/robustness/*/report.html"

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis
