# make study | make test | make bench — each creates .venv and installs the project when missing.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export MPLBACKEND := Agg

.PHONY: study baseline damping sensitivity envelope closed-loop rare-failures fmu test test-all bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

study: $(STAMP)
	$(PY) studies/min_time.py

baseline: $(STAMP)
	$(PY) studies/paper_baseline.py

damping: $(STAMP)
	$(PY) studies/damping.py

sensitivity: $(STAMP)
	$(PY) studies/sensitivity.py

envelope: $(STAMP)
	$(PY) studies/envelope.py

closed-loop: $(STAMP)
	$(PY) studies/closed_loop.py

rare-failures: $(STAMP)
	$(PY) studies/rare_failures.py

fmu: $(STAMP)
	$(PY) studies/virtual_commissioning.py

test: $(STAMP)
	$(PY) -m pytest -q -n auto

test-all: $(STAMP)
	$(PY) -m pytest -q -n auto -m ''

BENCH_STAMP := $(VENV)/.bench-installed

$(BENCH_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -e '.[test,bench]'
	touch $(BENCH_STAMP)

bench: $(BENCH_STAMP)
	$(PY) bench/run.py

clean:
	rm -rf $(VENV) results
