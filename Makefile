# Set-up and checks. `make demo` and `make test` are the two commands of the README.
VENV ?= .venv
PYTHON ?= python3
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo test lint format bench

# torch==2.13.0 first: a CPU build, so that stable-baselines3 does not pull a CUDA one.
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/trav-env demo

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

test: lint
	$(BIN)/pytest -n 2 --dist loadgroup --durations=15

bench: $(STAMP)
	$(BIN)/trav-env bench spline
	$(BIN)/trav-env bench env
	$(BIN)/trav-env bench vec
	$(BIN)/trav-env bench train
	$(BIN)/trav-env bench planner
	$(BIN)/trav-env bench scale
