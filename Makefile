# Every target bootstraps the local virtual environment by itself (.venv), so a fresh machine
# with only Python 3.11 and pip needs nothing else.
PYTHON ?= python3
# Every SITL/firmware process imports the 1.8 MB generated dialect (mavlink_defs/generated):
# compiled once into __pycache__ it loads in ~0.14 s instead of ~1.1 s, so bytecode caching is
# kept on even where the environment switches it off.
unexport PYTHONDONTWRITEBYTECODE
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
OUT ?= out

.PHONY: all venv run study test test-fast lint bench sitl clean

all: run

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

# Main job: start SITL, fly the thesis mission, write the log, the report and the study.
run: $(STAMP)
	$(PY) -m sitl.main_job --out $(OUT)

study: $(STAMP)
	$(PY) -m sitl.study --out $(OUT)/study

# The suite on two pytest-xdist workers (the machines have 2 cores; one worker alone leaves about
# one core idle, since many tests wait on real time or on a lockstep partner). worksteal: a worker
# that runs out takes queued tests from the other, so the long flights do not form a tail.
test: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m pytest -q -n 2 --dist worksteal --durations=25

# The quick subset (under a minute): everything not marked slow (no SITL processes, no whole flights)
test-fast: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m pytest -q -m "not slow"

lint: $(STAMP)
	$(PY) -m ruff check .

bench: $(STAMP)
	$(PY) -m sitl.bench_core
	$(PY) -m sitl.bench

# SITL for a ground station of your own (QGroundControl/MAVProxy on UDP 14550, MAVSDK on 14540)
sitl: $(STAMP)
	$(PY) -m sitl --speedup 1

clean:
	rm -rf $(VENV) $(OUT)
