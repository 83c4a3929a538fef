# pedopt: every target builds its own virtual environment first, so a fresh
# clone needs nothing but python3 (>= 3.11).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
RUNARGS ?=

.PHONY: venv test test-all docs lint format optimise-leg optimise-thigh uncertainty-leg uncertainty-thigh identifiability-femur impact bench clean

venv: $(STAMP)

# Reinstall when the package metadata changes (stale environment).
$(STAMP): pyproject.toml
	@if test -x $(BIN)/python; then \
		echo "reinstalling into $(VENV) (pyproject.toml changed)…"; \
	else \
		echo "installing into $(VENV) (first run only, about two minutes)…"; \
		$(PYTHON) -m venv $(VENV); \
	fi
	@$(BIN)/python -m pip install --quiet --upgrade pip
	@$(BIN)/python -m pip install --quiet -e '.[test,dask,rating,uncertainty,docs]'
	@touch $(STAMP)
	@echo "installed pedopt into $(VENV)"

test: $(STAMP)
	$(BIN)/ruff check pedopt tests corridors tools
	$(BIN)/ruff format --check pedopt tests corridors tools
	@$(MAKE) --no-print-directory docs
	$(BIN)/python -m pytest -m "not slow"

# everything, the slow tier included (the longer physics and end-to-end checks)
test-all: $(STAMP)
	$(BIN)/ruff check pedopt tests corridors tools
	$(BIN)/ruff format --check pedopt tests corridors tools
	@$(MAKE) --no-print-directory docs
	$(BIN)/python -m pytest

# The user guide (docs/, mkdocs.yml) as a site in site/: strict, so a broken link, a page
# missing from the nav or a nav entry without its page fails the build. Open site/index.html.
docs: $(STAMP)
	$(BIN)/mkdocs build --strict --site-dir site

lint: $(STAMP)
	$(BIN)/ruff check pedopt tests corridors tools

format: $(STAMP)
	$(BIN)/ruff format pedopt tests corridors tools
	$(BIN)/ruff check --fix pedopt tests corridors tools

optimise-leg: $(STAMP)
	$(BIN)/pedopt optimise leg $(RUNARGS)

optimise-thigh: $(STAMP)
	$(BIN)/pedopt optimise thigh $(RUNARGS)

# Uncertainty of a run's injury criteria (pedopt uncertainty). RUN=DIR analyses that run;
# without RUN, the default run runs/SEGMENT-default is made first (or resumed, or kept when
# finished). A second call resumes (or re-renders) the analysis. UNCARGS=... adds options.
RUN ?=
UNCARGS ?=

uncertainty-leg: $(STAMP)
	@$(MAKE) --no-print-directory _uncertainty SEGMENT=leg

uncertainty-thigh: $(STAMP)
	@$(MAKE) --no-print-directory _uncertainty SEGMENT=thigh

_uncertainty:
	@set -e; run="$(RUN)"; \
	if [ -z "$$run" ]; then \
	  run="runs/$(SEGMENT)-default"; \
	  if [ ! -f "$$run/manifest.json" ]; then \
	    if [ -f "$$run/config.toml" ]; then $(BIN)/python -m pedopt optimise $(SEGMENT) --resume "$$run"; \
	    else $(BIN)/python -m pedopt optimise $(SEGMENT) --out "$$run"; fi; \
	  fi; \
	fi; \
	resume=""; if [ -f "$$run/uncertainty/config.json" ]; then resume="--resume"; fi; \
	$(BIN)/python -m pedopt uncertainty "$$run" $$resume $(UNCARGS)

# Which variables one specimen's curve identifies, at one speed and at two: the femur
# example's synthetic population calibrated per specimen and analysed (about 10 minutes;
# resumes where it stopped). Writes runs/identifiability-femur/identifiability.md.
identifiability-femur: $(STAMP)
	$(BIN)/python tools/population_identifiability.py runs/identifiability-femur --jobs 2

# The calibrated limb struck by the shipped sedan (pedopt impact): the default leg and thigh
# runs are made first when absent (resumed when a config.toml has no manifest.json yet).
impact: $(STAMP)
	@set -e; for seg in leg thigh; do \
	  run="runs/$$seg-default"; \
	  if [ ! -f "$$run/manifest.json" ]; then \
	    if [ -f "$$run/config.toml" ]; then $(BIN)/python -m pedopt optimise $$seg --resume "$$run"; \
	    else $(BIN)/python -m pedopt optimise $$seg --out "$$run"; fi; \
	  fi; \
	done; \
	$(BIN)/python -m pedopt impact --leg runs/leg-default --thigh runs/thigh-default --out runs/impact

bench: $(STAMP)
	$(BIN)/pedopt bench --all

clean:
	rm -rf $(VENV) build *.egg-info
