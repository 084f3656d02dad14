# Two commands on a fresh machine:  `make demo` (the main job) and `make test`.
# Both install into .venv exactly the versions in constraints.txt (the set the tests and
# the demo were last run with); `make lock` refreshes that file from PyPI's newest releases
# that satisfy pyproject.toml's bounds (then run `make test` and commit both).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
CONSTRAINTS := constraints.txt

.PHONY: venv test lint typecheck unit demo bench lock clean

$(STAMP): pyproject.toml $(CONSTRAINTS)
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade 'pip>=24'
	$(BIN)/python -m pip install --quiet -c $(CONSTRAINTS) -e '.[dev]'
	touch $(STAMP)

venv: $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check shared netem operator_daemon remote_daemon bench tests

typecheck: $(STAMP)
	$(BIN)/mypy

test: lint typecheck
	$(BIN)/python -m pytest -q -ra

unit: $(STAMP)
	$(BIN)/python -m pytest -q -m "not integration"

demo: $(STAMP)
	$(BIN)/teleop-bench demo

bench: $(STAMP)  # every benchmark suite; regenerates docs/RESULTS.md (about 10 minutes)
	$(BIN)/teleop-bench report

lock:  # a fresh venv from pyproject.toml alone, frozen into constraints.txt
	rm -rf .lock-venv
	$(PY) -m venv .lock-venv
	.lock-venv/bin/python -m pip install --quiet --upgrade pip
	.lock-venv/bin/python -m pip install --quiet -e '.[dev]'
	{ echo "# pip constraints: the versions make test / make demo / .ci/run install."; \
	  echo "# Refresh with 'make lock' (then make test, and commit)."; \
	  .lock-venv/bin/python -m pip freeze --exclude-editable --all | grep -v -E '^(pip|setuptools|wheel)=='; \
	} > $(CONSTRAINTS)
	rm -rf .lock-venv

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache
