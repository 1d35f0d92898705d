# weed-mission — set-up, demo and tests. Everything installs into .venv.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: install demo test test-load lint bench clean

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/python -m mission.demo --out demo

lint: $(STAMP)
	$(BIN)/ruff check mission planner link replay geodesy tests benchmarks
	$(BIN)/ruff format --check mission planner link replay geodesy tests benchmarks

# Two test processes (pytest-xdist; WORKERS=N to change): the closed-loop tests spend much of
# their wall time waiting on a simulator, and they must hold beside other work anyway.
WORKERS ?= 2
test: $(STAMP) lint
	$(BIN)/python -m pytest -q -n $(WORKERS) --dist worksteal

# The closed-loop tests with two CPU-bound processes beside them (HOGS=N to change): the
# loop must hold under load (lockstep with the simulator, docs/run.md).
HOGS ?= 2
LOOP_TESTS := tests/test_lockstep.py tests/test_run_loop.py tests/test_run_spur.py \
	tests/test_sim_process.py tests/test_spurs_sim.py
test-load: $(STAMP)
	$(BIN)/python -m pytest -q --cpu-hogs $(HOGS) $(LOOP_TESTS)

bench: $(STAMP)
	$(BIN)/python benchmarks/plan_bench.py

clean:
	rm -rf $(VENV) demo .pytest_cache
