# Two commands on a fresh machine: `make demo` runs the main job, `make test` passes the tests.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
PKGS := $(sort $(dir $(wildcard ros_ws/src/*/setup.py)))
STAMP := $(VENV)/.installed

.PHONY: setup demo test lint bench ros-check clean

setup: $(STAMP)

# pip's and setuptools' chatter goes to $(VENV)/install.log; a failing install prints it.
$(STAMP): requirements.txt $(wildcard ros_ws/src/*/setup.py)
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	@echo 'installing into $(VENV) (log: $(VENV)/install.log)'
	@{ $(BIN)/python -m pip install -q --upgrade pip setuptools wheel \
	   && $(BIN)/python -m pip install -q -r requirements.txt $(addprefix -e ,$(PKGS)); } \
	   > $(VENV)/install.log 2>&1 || { cat $(VENV)/install.log; exit 1; }
	@touch $@

demo: setup
	$(BIN)/gait-sim run --out runs/demo

lint: setup
	$(BIN)/ruff check .

test: lint
	$(BIN)/python -m pytest -q

bench: setup
	$(BIN)/gait-sim bench --out runs/bench.json

# Opt-in, never part of `make test` or CI: the real ROS 2 graph against `gait-sim run`.
# Needs a sourced ROS 2 Jazzy (e.g. inside the image of docker/); ARGS go to the tool
# (trial files, --timings, --repeat N, --load N, --keep DIR; see --help).
ros-check:
	@command -v ros2 >/dev/null || { echo 'ros-check: no ROS 2 here; source /opt/ros/jazzy/setup.bash first' >&2; exit 2; }
	python3 ros_ws/src/gait_sim/gait_sim/ros_check.py $(ARGS)

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache
