# blindgrasp: `make run` and `make test` are all a fresh machine needs.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
RAY_STAMP := $(VENV)/.ray-stamp
RERUN_STAMP := $(VENV)/.rerun-stamp
HOST   ?= 127.0.0.1
PORT   ?= 8080

CHROMIUM := /usr/bin/chromium

.PHONY: install run paper test lint bench clean

# (Re)install when pyproject.toml changes; the venv is created if missing.
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# Ray (the optional extra blindgrasp[ray]: sweeps on a cluster) for the tests; `make run` does not need it.
$(RAY_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -e '.[dev,ray]'
	touch $(RAY_STAMP)

# Rerun (the optional extra blindgrasp[rerun]: `run --rrd`, the app's .rrd download) for the tests.
$(RERUN_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -e '.[dev,rerun]'
	touch $(RERUN_STAMP)

install: $(STAMP)

# Debian's chromium for the browser test (the machines have no internet for a browser download).
$(CHROMIUM):
	@if [ "$$(id -u)" = 0 ]; then \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; \
	else echo "the browser test needs Debian's chromium: sudo apt-get install chromium"; exit 1; fi

# The web app on http://$(HOST):$(PORT), MuJoCo backend, the paper's scenario.
run: install
	$(PY) -m blindgrasp serve --host $(HOST) --port $(PORT) --backend mujoco --scenario paper-steps

# The paper's experiment headless: data, summary and figures in runs/paper-steps/.
paper: install
	$(PY) -m blindgrasp run --scenario paper-steps --backend mujoco --out runs/paper-steps --progress

test: install $(RAY_STAMP) $(RERUN_STAMP) $(CHROMIUM)
	$(PY) -m pytest -q

lint: install
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

bench: install
	$(PY) -m blindgrasp bench

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .hypothesis
