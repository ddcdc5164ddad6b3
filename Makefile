# Two set-up commands on a fresh machine: `make demo` and `make test`; each creates .venv
# when missing and installs the project into it.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export PYTHONHASHSEED := 0

.PHONY: demo test bench install clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade pip >/dev/null
	$(BIN)/python -m pip install -e ".[test,serial]"
	touch $(STAMP)

install: $(STAMP)

# the small closed-loop comparison: state-based SHOSLIF-N and the baselines on eb2_corner
demo: $(STAMP)
	$(BIN)/shoslif-sim run experiments/configs/demo.yaml --workers 2

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/shoslif-sim bench all --json

clean:
	rm -rf $(VENV) results .pytest_cache
