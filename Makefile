# blindgrasp: `make run` and `make test` are all a fresh machine needs.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
RAY_STAMP := $(VENV)/.ray-stamp
RERUN_STAMP := $(VENV)/.rerun-stamp
VIDEO_STAMP := $(VENV)/.video-stamp
DOCS_STAMP := $(VENV)/.docs-stamp
# KaTeX renders the site's math while it is built (node); docs/package-lock.json pins it.
KATEX  := docs/node_modules/katex/dist/katex.min.js
# HOST and PORT: unset, the server's own defaults (app/web/defaults.py: 127.0.0.1, 8080 or the next free port).
HOST   ?=
PORT   ?=

CHROMIUM := /usr/bin/chromium
WORKERS ?= 3

.PHONY: install run paper test test-fast test-stress lint bench docs clean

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

# The video (the optional extra blindgrasp[video]: `run --video`, the app's video download) for the tests.
$(VIDEO_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -e '.[dev,video]'
	touch $(VIDEO_STAMP)

# The docs site's tools (the optional extra blindgrasp[docs]) for `make docs` and the tests.
$(DOCS_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -e '.[dev,docs]'
	touch $(DOCS_STAMP)

install: $(STAMP)

# Debian's chromium for the browser test (the machines have no internet for a browser download).
$(CHROMIUM):
	@if [ "$$(id -u)" = 0 ]; then \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; \
	else echo "the browser test needs Debian's chromium: sudo apt-get install chromium"; exit 1; fi

# An offscreen OpenGL for the video test: EGL (libegl1 pulls in Mesa's libegl-mesa0), the GL library
# PyOpenGL's EGL platform loads (libopengl0) and Mesa's software renderer swrast (libgl1-mesa-dri).
GL_PACKAGES := libegl1 libopengl0 libgl1-mesa-dri
.PHONY: offscreen-gl
offscreen-gl:
	@if ! dpkg -s $(GL_PACKAGES) >/dev/null 2>&1; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $(GL_PACKAGES); \
	  else echo "the video test needs an offscreen OpenGL: sudo apt-get install $(GL_PACKAGES)"; exit 1; fi; \
	fi

# node and npm for KaTeX (Debian's, where the machine has none: the machines reach no other download).
.PHONY: node
node:
	@if ! command -v node >/dev/null 2>&1 || ! command -v npm >/dev/null 2>&1; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq nodejs npm; \
	  else echo "the docs need node and npm: sudo apt-get install nodejs npm"; exit 1; fi; \
	fi

$(KATEX): docs/package.json docs/package-lock.json | node
	cd docs && npm ci --no-audit --no-fund --ignore-scripts --loglevel=error
	touch $(KATEX)

# The docs site into docs/_build/html (open docs/_build/html/index.html); warnings are errors.
docs: $(DOCS_STAMP) $(KATEX)
	$(VENV)/bin/sphinx-build -W --keep-going -q -b html docs docs/_build/html

# The web app (http://127.0.0.1:8080 unless HOST or PORT say otherwise), MuJoCo backend, the paper's scenario.
run: install
	$(PY) -m blindgrasp serve $(if $(HOST),--host $(HOST)) $(if $(PORT),--port $(PORT)) --backend mujoco --scenario paper-steps

# The paper's experiment headless: data, summary and figures in runs/paper-steps/.
paper: install
	$(PY) -m blindgrasp run --scenario paper-steps --backend mujoco --out runs/paper-steps --progress

# WORKERS test workers (pytest-xdist; a file's tests stay on one worker, which its fixtures share,
# and the tests with a browser page on two: tests/conftest.py), the kernels compiled first (both
# backends side by side) so that the workers do not compile them twice. Three on two cores: the
# suite waits more than it computes (paced simulations, page loads), a core and a half is busy.
# --durations: the slowest tests in every log, where a suite that grows slow is seen first.
# tests/test_docs.py builds the docs site afresh (warnings as errors) and opens it in chromium.
test: install $(RAY_STAMP) $(RERUN_STAMP) $(VIDEO_STAMP) $(DOCS_STAMP) $(KATEX) $(CHROMIUM) offscreen-gl
	$(PY) -c "from blindgrasp.sim.backends import compile_kernels; compile_kernels()"
	$(PY) -m pytest -q -n $(WORKERS) --dist loadgroup --durations=15

# The edit loop's tier: everything but the browser tests (the page) and the soaks; `make test` runs all.
test-fast: install $(RAY_STAMP) $(RERUN_STAMP) $(VIDEO_STAMP) $(DOCS_STAMP) $(KATEX) offscreen-gl
	$(PY) -c "from blindgrasp.sim.backends import compile_kernels; compile_kernels()"
	$(PY) -m pytest -q -n $(WORKERS) --dist loadgroup -m "not browser and not soak"

# The suite RUNS times in a row with HOGS CPU-bound processes beside it (tests/stress.py starts and
# stops them): a test that fails only under load is a bug.
RUNS ?= 3
HOGS ?= 2
test-stress: install $(RAY_STAMP) $(RERUN_STAMP) $(VIDEO_STAMP) $(DOCS_STAMP) $(KATEX) $(CHROMIUM) offscreen-gl
	$(PY) tests/stress.py --runs $(RUNS) --hogs $(HOGS) --workers $(WORKERS)

lint: install
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

bench: install
	$(PY) -m blindgrasp bench

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .hypothesis docs/_build docs/node_modules
