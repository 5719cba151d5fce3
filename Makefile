# faultwatch: everything a fresh machine needs (python3 >= 3.11 and make).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
OUT    ?= out/thesis

.PHONY: venv demo test bench tep suite skab clean live test-live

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

## Live operations (docs/live.md): a simulated motor served over OPC UA, `watch`
## reading it, the dashboard on http://127.0.0.1:8050/ (Ctrl-C stops all three).
LIVE := out/live
FW   := $(VENV)/bin/faultwatch
$(LIVE)/model.json: | venv
	mkdir -p $(LIVE)
	$(FW) simulate motor -o $(LIVE)/train1.csv --setpoint 1112 --duration 20 --seed 1
	$(FW) simulate motor -o $(LIVE)/train2.csv --setpoint 0:900,8:1300,14:1000 --duration 20 --seed 2
	$(FW) simulate motor -o $(LIVE)/train3.csv --setpoint 0:1200,6:700,12:1440 --duration 20 --seed 3
	$(FW) fit $(LIVE)/train1.csv $(LIVE)/train2.csv $(LIVE)/train3.csv --commands u_cmd --exclude setpoint -o $@

live: venv $(LIVE)/model.json
	@bash -c 'trap "kill \$$(jobs -p) 2>/dev/null" EXIT; \
	  $(FW) simulate motor --serve opcua --port 4840 --duration 600 \
	    --fault sensor-bias:speed@60+20=50 --fault actuator-gain@240+30=0.7 & \
	  $(FW) watch $(LIVE)/model.json --input opc.tcp://127.0.0.1:4840 \
	    --alarms $(LIVE)/alarms.sqlite --reset & \
	  $(FW) serve --alarms $(LIVE)/alarms.sqlite --port 8050 & \
	  sleep 3; echo; echo "live dashboard: http://127.0.0.1:8050/  (faults at 60 s and 240 s; Ctrl-C stops)"; \
	  wait'

## The live tests alone, with the 60 s load test of the issue (make test runs 12 s).
test-live: venv
	FAULTWATCH_LOAD_SECONDS=60 $(PY) -m pytest -q -p no:cacheprovider tests/test_live_api.py tests/test_live_e2e.py tests/test_live_mqtt.py tests/test_live_load.py
