# Two commands on a fresh clone with only python3 present:
#   make demo   creates .venv if missing, installs from PyPI, runs the demo
#   make test   same venv, runs the whole test suite
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
INSTALLED := $(VENV)/.rfsea-installed

.PHONY: demo test benchmark bags clean

$(INSTALLED): setup.py setup.cfg package.xml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	@echo "installing rfsea_ros and its dependencies (ROS 2 Jazzy from PyPI) into $(VENV)..."
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install -qq -e ".[ros,test]"
	@touch $@

# The live simulated stage (10 s at 1 kHz, both axes, motor driven, 50 N at 1 Hz); the same for 5 s
# on a stage that is not the model (Coulomb friction 3 mN m at the motor and 2 N at the load, the
# torque constant 10 % off; the parameter file knows none of it); a simulated hand
# moving the load with the motor off and under each zero-force controller (what it felt, at the
# end of each run); then the offline comparison of every estimator on the thesis's cases with plots
# in out/demo/plots.
demo: $(INSTALLED)
	ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $(VENV)/bin/stage --ros-args -p duration_s:=10.0 --log-level warn
	ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $(VENV)/bin/stage --ros-args -p duration_s:=5.0 \
	  -p plant_motor_coulomb_friction:=0.003 -p plant_load_coulomb_friction:=2.0 \
	  -p plant_torque_constant_error:=0.1 --log-level warn
	@for mode in none spring estimate; do \
	  ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $(VENV)/bin/stage --ros-args -p controller:=$$mode \
	    -p hand:=slow_oscillation -p drive:=false -p axes:=[x] -p duration_s:=5.0 \
	    -p print_period_s:=1000.0 --log-level warn || exit 1; \
	done
	$(VENV)/bin/rfsea demo -o out/demo

# the gates first (lint, formatting, types: ruff.toml, mypy.ini), then the suite
test: $(INSTALLED)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy
	$(PY) -m pytest test

# every script runs; the status is 1 if any of them found a target not met
benchmark: $(INSTALLED)
	@status=0; \
	$(PY) scripts/benchmark_observers.py || status=1; \
	$(PY) scripts/benchmark_robustness.py || status=1; \
	$(PY) scripts/benchmark_smoother.py || status=1; \
	$(PY) scripts/measure_report_memory.py || status=1; \
	$(PY) scripts/benchmark_replay.py || status=1; \
	$(PY) scripts/benchmark_zero_force.py || status=1; \
	$(PY) scripts/benchmark_safety.py || status=1; \
	$(PY) scripts/benchmark_identify.py || status=1; \
	$(PY) scripts/benchmark_estimator_latency.py || status=1; \
	$(PY) scripts/measure_loop_delay.py --busy || status=1; \
	$(PY) scripts/zero_force_faults.py --busy || status=1; \
	$(PY) scripts/fault_injection.py --busy || status=1; \
	exit $$status

bags: $(INSTALLED)
	$(VENV)/bin/rfsea simulate thesis_no_drive thesis_drive fast_push zero_force_slow_push zero_force_fast_push zero_force_slow_push_estimate zero_force_fast_push_estimate --axes x -o bags --overwrite
	$(VENV)/bin/rfsea simulate calibration --duration 12 --axes x -o bags --overwrite

clean:
	rm -rf out build install log .pytest_cache
