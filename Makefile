# Every target bootstraps the local virtual environment by itself (.venv), so a fresh machine
# with only Python 3.11 and pip needs nothing else.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
OUT ?= out

.PHONY: all venv run study test lint bench clean

all: run

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

# Main job: fly the thesis mission (see README).
run: $(STAMP)
	$(PY) -m sitl.study --out $(OUT)/study

study: $(STAMP)
	$(PY) -m sitl.study --out $(OUT)/study

test: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m pytest -q

lint: $(STAMP)
	$(PY) -m ruff check .

bench: $(STAMP)
	$(PY) -m sitl.bench_core

clean:
	rm -rf $(VENV) $(OUT)
