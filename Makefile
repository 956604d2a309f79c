# The two commands of the README:
#   make demo   simulate a DAVIS346 recording, calibrate it live through the node, print the result
#   make test   run the test suite
# Both set up .venv/ first when needed (scripts/setup_env.sh, idempotent).
# DDS stays on loopback for everything started from here.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
# One OpenBLAS thread (see ibec3_ros/runtime.py); the console scripts set it themselves.
export OPENBLAS_NUM_THREADS ?= 1
PY := .venv/bin/python

.PHONY: setup demo test bench lint coverage mutation clean

setup:
	@scripts/setup_env.sh

demo: setup
	$(PY) -m ibec3_ros.demo

test: setup
	$(PY) -m pytest -n 2 --dist loadfile --durations=15 test

# make bench: every section; make bench accuracy flashing: those sections only (the
# sections are benchmarks/run.py's: it names them when given an unknown one).
BENCH_SECTIONS := $(filter-out bench,$(MAKECMDGOALS))
bench: setup
	$(PY) -m benchmarks.run $(BENCH_SECTIONS)
ifneq ($(filter bench,$(MAKECMDGOALS)),)
$(BENCH_SECTIONS):
	@:
endif

# Statement coverage of every module, across the processes the tests start (nodes,
# helpers, workers), and every except branch reached (scripts/coverage_check.py).
coverage: setup
	rm -rf .cache/coverage && mkdir -p .cache/coverage
	$(PY) -m coverage run -m pytest -q -p no:cacheprovider test
	$(PY) -m coverage combine -q
	$(PY) scripts/coverage_check.py

# Mutation testing of the decoders and the camera_info writer ([mutmut] in setup.cfg);
# four to five hours on 2 cores from scratch, resumable (results kept in mutants/).
# Not part of make test.
mutation: setup
	$(PY) -m pip install -q -r requirements-mutation.txt
	.venv/bin/mutmut run
	.venv/bin/mutmut results

lint: setup
	$(PY) -m flake8 ibec3_ros test benchmarks launch

clean:
	rm -rf build .pytest_cache
