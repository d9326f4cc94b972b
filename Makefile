# Two set-up commands on a fresh machine: `make demo` and `make test`. Both create .venv when it is missing.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test install bench scenarios leg-loss-study sweep odometry-suite clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

# Non-editable install: it also installs the ROS 2 layout (ament index, lib/<pkg>/<exe>) that `ros2 run` needs.
$(STAMP): $(BIN)/python pyproject.toml $(shell find crawler_* params ament launch -type f -not -path "*/__pycache__/*" 2>/dev/null)
	$(BIN)/pip install -q ".[test]"
	$(BIN)/python -m crawler_bringup.compile_kernels   # numba kernels into the cache once, not at each node's first start
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/crawler-demo --out demo_output

test: $(STAMP)
	CRAWLER_REQUIRE_INSTALLED=1 $(BIN)/python -m pytest -q tests

# The speed targets as one table (bench/results.md, .json), about 10 min; BENCH_ARGS=--quick: about 3 min
bench: $(STAMP)
	$(BIN)/python bench/run_all.py $(BENCH_ARGS)

scenarios: $(STAMP)
	$(BIN)/python -m crawler_bringup.scenario --all --out scenario_output

# Fig. 5.11-5.13: 3 legs x 3 speeds x 4 settings (reflexes off on loss), 80 s each (36 runs, about 12 min on 2 cores)
leg-loss-study: $(STAMP)
	$(BIN)/python -m crawler_bringup.leg_loss_study --jobs 2 --speeds-mps 0.01,0.02,0.03 --out leg_loss_study

# Leg odometry course suite: 30 courses (tuning + held-out halves), closed loop + odometry, 2 processes at nice 10;
# writes docs/odometry_suite.md and docs/img/odometry_suite_*.png (evo figures where the 'eval' extra is installed)
odometry-suite: $(STAMP)
	nice -n 10 $(BIN)/python -m crawler_bringup.odometry_suite --jobs 2 --demo --out odometry_suite_output --docs docs

sweep: $(STAMP)
	$(BIN)/crawler-gait-sim sweep --out sweep_output

clean:
	rm -rf $(VENV) build *.egg-info demo_output scenario_output leg_loss_study sweep_output odometry_suite_output
