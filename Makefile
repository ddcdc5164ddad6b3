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

demo: $(STAMP)
	$(BIN)/shoslif-sim collect --world eb3_loop --laps 1 --protocol continuous \
		--out results/demo/eb3_teacher_lap --overwrite --seed 0 --json
	$(BIN)/shoslif-sim view --world eb3_loop --out results/demo/eb3_loop.png --seed 0 --json

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/shoslif-sim bench all --json

clean:
	rm -rf $(VENV) results .pytest_cache
