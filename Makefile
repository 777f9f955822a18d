# Every target sets itself up on a fresh machine: it creates .venv if missing and installs
# the package with its dev and dask extras, then acts.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup test lint reproduce reproduce-ci bench terrains clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev,dask]'
	touch $(STAMP)

setup: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest

lint: $(STAMP)
	$(BIN)/ruff check neuroplan tests

terrains: $(STAMP)
	@mkdir -p results/terrains
	@for t in a b c d e; do for v in uwv asv; do \
	  $(BIN)/neuroplan terrain $$t --vehicle $$v --out results/terrains/$$t-$$v.png || exit 1; \
	done; done
	@echo "terrain figures in results/terrains/"

# Until the paper experiment lands, the main job draws every terrain with its paths.
reproduce: terrains

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis
