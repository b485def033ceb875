# Every user-facing target depends on the virtual environment, so `make test` works on a
# fresh machine. torch is pinned to the CPU wheel that lies on this disk.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
PROFILE ?= paper
RESULTS ?= results

.PHONY: install test bench reproduce figures status clean

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,ray,clients]'
	touch $(STAMP)

test: $(STAMP)
	MPLBACKEND=Agg $(PY) -m pytest

bench: $(STAMP)
	$(PY) -m pipeline bench

reproduce: $(STAMP)
	$(PY) -m pipeline reproduce --profile $(PROFILE) --results $(RESULTS)

figures: $(STAMP)
	$(PY) -m pipeline figures --results $(RESULTS)

status: $(STAMP)
	$(PY) -m pipeline status --profile $(PROFILE) --results $(RESULTS)

clean:
	rm -rf $(VENV) .pytest_cache
