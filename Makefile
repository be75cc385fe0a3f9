# Two commands matter: `make demo` (main job) and `make test` (the suite).
# Both create .venv from nothing and install the project with its dependencies.
PYTHON ?= python3
VENV ?= .venv
BIN = $(VENV)/bin

.PHONY: demo batch test bench clean

$(BIN)/.installed: pyproject.toml setup.py
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade pip
	$(BIN)/python -m pip install -e '.[ros,dev]'
	touch $@

# Case E as three ROS 2 nodes (simulator, controller, recorder) in lockstep, recorded
# to MCAP, then the figures and summary table of the recording.
demo: $(BIN)/.installed
	$(BIN)/esail launch E --out bags/case_E.mcap
	$(BIN)/esail analyze bags/case_E.mcap --out bags/case_E_analysis

batch: $(BIN)/.installed
	$(BIN)/esail run E --out bags/case_E_batch.npz

# The numba kernels compile once, in pytest's main process (tests/conftest.py), before
# the workers start; then one worker per core takes whole test files (module fixtures).
test: $(BIN)/.installed
	$(BIN)/ruff check esail_ros msgs_util tests bench
	$(BIN)/python -m pytest -q -n auto --dist loadfile

bench: $(BIN)/.installed
	$(BIN)/python bench/bench_case_e.py
	$(BIN)/python bench/bench_ros.py

clean:
	rm -rf $(VENV) build *.egg-info
