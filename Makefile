# Everything runs inside .venv, created on first use from the machine's python3.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: all install demo test test-fast fmus bench clean

all: test

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,dask]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(PY) -m orchestration run --output results

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy
	$(VENV)/bin/pylint --score=n --disable=all --enable=pointless-statement,expression-not-assigned \
		orchestration plant_src controller_src
	$(PY) -m pytest -q

# the core of the suite in under a minute: no FMU build, no gcc, no figures, nothing slow
test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not slow and not gcc and not fmus and not plots"

fmus: $(STAMP)
	$(PY) -m orchestration build --fmu-dir fmus

# every benchmark, one after the other; writes docs/measurements/ (commit it). A smoke run of all:
# $(PY) benchmarks/run_all.py --quick --jobs 3 --measurements-dir /tmp/m
bench: $(STAMP)
	$(PY) benchmarks/run_all.py

clean:
	rm -rf results results-adaptive reference fmus/*.fmu fmus/fmi3/*.fmu .pytest_cache
