# Every user-facing target depends on the virtual environment, so `make test` works on a
# fresh machine. torch is pinned to the CPU wheel that lies on this disk.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
PROFILE ?= paper
# RESULTS: the results folder; unset, each profile's own (results/ for paper, results-<profile>/)
RESULTS ?=

.PHONY: install test bench reproduce figures status clean chromium browser-test

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,ray,clients,remote]'
	touch $(STAMP)

# One pytest worker per core, a test file per worker, the slowest files first (tests/conftest.py);
# the smoke test files share one smoke reproduce per session (tests/stages/conftest.py)
test: $(STAMP) chromium
	WEB_VIEWER_TEST=required MPLBACKEND=Agg $(PY) -m pytest -n auto --dist loadfile

bench: $(STAMP)
	$(PY) -m pipeline bench

reproduce: $(STAMP)
	$(PY) -m pipeline reproduce --profile $(PROFILE) $(if $(RESULTS),--results $(RESULTS))

figures: $(STAMP)
	$(PY) -m pipeline figures --results $(or $(RESULTS),results)

status: $(STAMP)
	$(PY) -m pipeline status --profile $(PROFILE) $(if $(RESULTS),--results $(RESULTS))

clean:
	rm -rf $(VENV) .pytest_cache

# Debian's Chromium for the web-viewer test (tests/record/test_web_viewer.py): installed when
# /usr/bin/chromium is missing (as root, else through sudo). With WEB_VIEWER_TEST=required a
# missing Chromium fails that test instead of skipping it.
chromium:
	@if [ ! -x /usr/bin/chromium ]; then \
	  sudo=$$([ "$$(id -u)" = 0 ] || echo sudo); \
	  $$sudo apt-get update -qq && \
	  $$sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium; \
	fi

# Rerun's web viewer on a fresh recording in headless Chromium alone (15-40 s; `make test` runs it too)
browser-test: $(STAMP) chromium
	WEB_VIEWER_TEST=required MPLBACKEND=Agg $(PY) -m pytest tests/record/test_web_viewer.py
