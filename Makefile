# blindgrasp: `make run` and `make test` are all a fresh machine needs.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
HOST   ?= 127.0.0.1
PORT   ?= 8080

.PHONY: install run test lint bench clean

# (Re)install when pyproject.toml changes; the venv is created if missing.
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

# Until the web app lands: the paper's experiment, headless.
run: install
	$(PY) -m app run --scenario paper-steps --backend mujoco --out runs/paper-steps --progress

test: install
	$(PY) -m pytest -q

lint: install
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

bench: install
	$(PY) -m app bench

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .hypothesis
