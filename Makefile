# Two commands set everything up on a fresh machine (Python 3 and make only):
#   make run    -> creates/reuses .venv, installs flexarm, runs the main job
#   make test   -> creates/reuses .venv, installs flexarm[dev], runs lint and the test suite
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.setup-stamp

.PHONY: run test lint bench setup clean browser docs

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[dev]"
	@touch $(STAMP)

setup: $(STAMP)

run: $(STAMP)
	$(VENV)/bin/flexarm run

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks

# Debian's Chromium for the end-to-end Meshcat test (Playwright drives /usr/bin/chromium; no browser download).
browser:
	@command -v chromium >/dev/null 2>&1 || { SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && $$SUDO apt-get install -y -qq chromium >/dev/null; } || \
	  echo "warning: could not install chromium; the browser test will be skipped"

test: $(STAMP) browser
	$(VENV)/bin/ruff check src tests benchmarks
	$(VENV)/bin/flexarm compile --jobs 2 || echo "warning: a compiled kernel could not be built; its Python path is used"
	$(PY) -m pytest -q; rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; exit 0; fi; exit $$rc

# The Sphinx site into docs/_build/html, offline, warnings as errors (API stubs generated into docs/api); the
# notebooks executed first by the test suite's runner (docs/_executed) and rendered with their outputs.
docs: $(STAMP)
	$(PY) -m pip install --quiet -e ".[docs]"
	rm -rf docs/_executed && $(PY) tests/_notebook_runner.py docs/_executed notebooks/*.ipynb
	FLEXARM_EXECUTED_NOTEBOOKS=docs/_executed $(PY) -m sphinx -b html -W --keep-going -q docs docs/_build/html
	@echo "docs: open docs/_build/html/index.html"

bench: $(STAMP)
	$(PY) -m pip install --quiet -e ".[dev,bench]"
	for b in benchmarks/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) build dist src/*.egg-info .pytest_cache .ruff_cache .hypothesis docs/_build docs/api
