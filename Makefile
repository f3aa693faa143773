# Set-up and checks. `make demo` and `make test` are the two commands of the README.
VENV ?= .venv
PYTHON ?= python3
BIN := $(VENV)/bin
BASE := $(VENV)/.base
DEMO_STAMP := $(VENV)/.installed-train
STAMP := $(VENV)/.installed

.PHONY: install demo test pytest lint format bench check-install docs

# torch==2.13.0 first: a CPU build, so that stable-baselines3 does not pull a CUDA one.
$(BASE):
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	touch $(BASE)

# the demo needs the train extra only (SB3 for the shipped policies)
$(DEMO_STAMP): pyproject.toml $(BASE)
	$(BIN)/python -m pip install --quiet -e ".[train]"
	touch $(DEMO_STAMP)

# everything: every extra, the test, lint and docs tools
$(STAMP): pyproject.toml $(BASE)
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

demo: $(DEMO_STAMP)
	$(BIN)/trav-env demo

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

# the whole suite: lint, the tests, the docs built with warnings as errors, the wheel's base install
test: lint pytest docs check-install

pytest: $(STAMP)
	$(BIN)/pytest -n 2 --dist loadgroup --durations=15

bench: $(STAMP)
	$(BIN)/trav-env bench spline
	$(BIN)/trav-env bench env
	$(BIN)/trav-env bench vec
	$(BIN)/trav-env bench train
	$(BIN)/trav-env bench planner
	$(BIN)/trav-env bench scale

# The documentation (docs/_build/html), offline, warnings as errors: the episode animations and
# the paper's plans are made first (docs/_generated), the results tables come from docs/results.
docs: $(STAMP)
	$(BIN)/python docs/scripts/animate.py docs/_generated
	$(BIN)/python docs/scripts/record.py docs/_generated/paper_plans.json -- \
		trav-env plan --scenario paper --tf 8 9 10 11 --plot docs/_generated/paper --json {json}
	$(BIN)/sphinx-build -W --keep-going -n -q -b html docs docs/_build/html
	@echo "docs: docs/_build/html/index.html"

# The wheel in a fresh venv with no extra, as a new user installs it: the base commands run,
# an extra's command names its extra, and only trav_env is importable.
CHECK := $(abspath build/check-install)
check-install: $(STAMP)
	rm -rf $(CHECK) && mkdir -p $(CHECK)/run
	$(BIN)/python -m pip wheel --no-deps --no-build-isolation -q -w $(CHECK) .
	$(PYTHON) -m venv $(CHECK)/venv
	$(CHECK)/venv/bin/python -m pip install -q $(CHECK)/trav_env-*.whl
	cd $(CHECK)/run && ../venv/bin/trav-env --help > /dev/null
	cd $(CHECK)/run && ../venv/bin/trav-env map --scenario paper
	cd $(CHECK)/run && ../venv/bin/trav-env plan --scenario paper --tf 8
	cd $(CHECK)/run && ../venv/bin/trav-env rollout --agent astar-pp
	cd $(CHECK)/run && ../venv/bin/trav-env evaluate --agents scvx astar-pp --episodes 5
	cd $(CHECK)/run && ! ../venv/bin/trav-env train --help 2> err.txt; grep -q 'trav-env\[train\]' err.txt
	cd $(CHECK)/run && ! ../venv/bin/python -c "import baselines" 2> /dev/null
	cd $(CHECK)/run && ! ../venv/bin/python -c "import training" 2> /dev/null
	@echo "check-install: the wheel's base install works"
