# Two commands on a fresh machine: `make demo` runs the main job, `make test` passes the tests.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
PKGS := $(sort $(dir $(wildcard ros_ws/src/*/setup.py)))
STAMP := $(VENV)/.installed

.PHONY: setup demo test lint bench clean

setup: $(STAMP)

$(STAMP): requirements.txt $(wildcard ros_ws/src/*/setup.py)
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip setuptools wheel
	$(BIN)/python -m pip install -q -r requirements.txt $(addprefix -e ,$(PKGS))
	touch $@

demo: setup
	$(BIN)/gait-sim run --out runs/demo

lint: setup
	$(BIN)/ruff check .

test: lint
	$(BIN)/python -m pytest -q

bench: setup
	$(BIN)/gait-sim bench --out runs/bench.json

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache
