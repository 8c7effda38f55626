# fayet_ros — set-up, tests, demo, bundled bags, benchmarks, lint.
# Every target that may start rclpy runs with DDS discovery on localhost only.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= 42
export RMW_IMPLEMENTATION ?= rmw_fastrtps_cpp
export PYTHONUNBUFFERED := 1
# one BLAS thread for the scripts, tests and benchmarks, as the console scripts set it
export OPENBLAS_NUM_THREADS ?= 1
export OMP_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1

.PHONY: venv test test-install demo demo-arm demo-excite bags bench bench-targets accuracy profile lint format typecheck check clean FORCE

# The package is installed editable in setuptools' "strict" mode: a plain path entry to a tree
# of links to the sources (build/__editable__.*), no import hook (60 ms of start-up) and no
# deprecation warning (the "compat" mode); the note setuptools prints about the link tree
# ("do not remove build/__editable__...") is silenced. New modules need new links: LINKED
# re-installs when the list of modules changes, and only then.
MODULES := $(sort $(shell find fayet_ros -name '*.py'))
LINKED := $(VENV)/.linked

venv: $(LINKED)

$(STAMP): requirements.txt setup.py package.xml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	rm -f $(LINKED)
	touch $(STAMP)

$(LINKED): $(STAMP) FORCE
	@echo '$(MODULES)' | cmp -s - $@ || { \
	  PYTHONWARNINGS=ignore::UserWarning:setuptools.command.editable_wheel \
	  $(PY) -m pip install --quiet --no-deps --no-build-isolation -e . \
	    --config-settings editable_mode=strict && \
	  echo '$(MODULES)' > $@; }
	@# byte code even where PYTHONDONTWRITEBYTECODE is set (this shell sets it)
	@$(PY) -m compileall -q $$($(PY) -c 'import fayet_ros, os; print(os.path.dirname(fayet_ros.__file__))')

FORCE:

# two workers (pytest-xdist), tests dealt one by one (test_fleet.py alone outlasts the rest
# when whole files are dealt), each worker on a DDS domain of its own (test/conftest.py:
# ROS_DOMAIN_ID + the worker's number); the fresh `pip install .` of test/test_install.py is
# `make test-install`, its own CI step
test: $(LINKED)
	$(PY) -m pytest -q -n 2 -m 'not install'

test-install: $(LINKED)
	$(PY) -m pytest -q test/test_install.py

demo: $(LINKED)
	$(PY) -m fayet_ros.ros.demo bags/payload_noisy

# the node takes its poses from the joint states and the URDF of a robot stack's recording
demo-arm: $(LINKED)
	$(PY) -m fayet_ros.ros.demo bags/arm_noisy --rate 2

# design -> simulate -> identify on the bundled arm: the motion fayet_excite designs for it
# (30 s, the bundled recording's start, within 0.6 rad of it, at half the URDF's speeds, the
# sensor 15 cm above the table), recorded as the arm would record it, then identified
EXCITE := build/demo-excite
demo-excite: $(LINKED)
	@mkdir -p $(EXCITE) && rm -rf $(EXCITE)/bag
	$(VENV)/bin/fayet_excite --robot-description bags/arm_noisy --body-frame ft_sensor \
	  --start 0 -1.7 1.6 -1.5 -1.4 0 --range 0.6 --min-height 0.9 --payload 1.5 0 0 0.05 \
	  --out $(EXCITE)/motion.csv --out $(EXCITE)/motion.yaml
	$(VENV)/bin/fayet_simulate $(EXCITE)/bag --scenario arm --trajectory $(EXCITE)/motion.csv \
	  --noisy --bias-force 1.2 -0.7 2.5 --bias-torque 0.05 -0.08 0.03
	$(VENV)/bin/fayet_identify $(EXCITE)/bag --joint-states /joint_states

bags: $(LINKED)
	$(PY) scripts/make_bags.py bags

bench: $(LINKED)
	$(PY) bench/run.py

# every row of the speed targets measured side by side in one run (also the end of make bench)
bench-targets: $(LINKED)
	$(PY) bench/bench_targets.py

# the README's table of measured accuracy on the bundled bags
accuracy: $(LINKED)
	$(PY) scripts/accuracy_table.py

# where an offline identification spends its time: make profile BAG=bags/payload_noisy ARGS='...'
BAG ?= bags/payload_noisy
profile: $(LINKED)
	$(PY) scripts/profile_identify.py $(BAG) $(ARGS)

lint: $(LINKED)
	$(VENV)/bin/ruff check fayet_ros test bench scripts

format: $(LINKED)
	$(VENV)/bin/ruff format --check fayet_ros test bench scripts

typecheck: $(LINKED)
	$(VENV)/bin/mypy

# what CI checks before the tests: lint, format, types
check: lint format typecheck

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
