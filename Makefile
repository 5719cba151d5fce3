# faultwatch: everything a fresh machine needs (python3 >= 3.11 and make).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
OUT    ?= out/thesis

.PHONY: venv demo test bench tep suite skab clean

$(VENV)/.installed: requirements/lock.txt pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements/lock.txt
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $@

venv: $(VENV)/.installed

## The main job on built-in data.
demo: venv
	$(VENV)/bin/faultwatch demo --out $(OUT)

## The test suite (what CI runs): lint and format check, then the tests and the
## docstring examples (pytest collects both; see pyproject.toml).
test: venv
	$(VENV)/bin/ruff check src tests benchmarks
	$(VENV)/bin/ruff format --check src tests benchmarks
	$(PY) -m pytest -n 2 -q

BENCH_VENV := benchmarks/.venv
$(BENCH_VENV)/.installed: requirements/lock.txt pyproject.toml
	$(PYTHON) -m venv $(BENCH_VENV)
	$(BENCH_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(BENCH_VENV)/bin/python -m pip install --quiet -r requirements/lock.txt process-improve==2.2.0 bibmon==1.2.0
	$(BENCH_VENV)/bin/python -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $@

## Speed and memory benchmarks (peers installed in benchmarks/.venv only).
bench: $(BENCH_VENV)/.installed
	$(BENCH_VENV)/bin/python benchmarks/run.py

## The Tennessee Eastman benchmark and the scenario suite.
tep: venv
	$(VENV)/bin/faultwatch benchmark tep --out out/tep

suite: venv
	$(VENV)/bin/faultwatch experiment suite --out out/suite

## The SKAB benchmark on the development subset in ../shared/skab (GPL-3.0 data, not shipped).
SKAB ?= ../shared/skab
skab: venv
	$(VENV)/bin/faultwatch benchmark skab --data $(SKAB) --out out/skab

clean:
	rm -rf $(VENV) out
