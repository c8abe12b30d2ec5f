# Two entry points for a fresh machine: `make demo` and `make test`.
# Both create .venv and install what they need.

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip

.PHONY: demo test bench check clean

$(VENV)/.runtime: pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "Python >= 3.11 is needed")'
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install -q --disable-pip-version-check -e .
	# Compile the planner's JIT kernels once here, not at a mission's start.
	$(PY) -c 'from services.mapping.wavefront import warm_up; warm_up()'
	touch $@

$(VENV)/.test: $(VENV)/.runtime
	$(PIP) install -q --disable-pip-version-check -e '.[test]'
	touch $@

demo: $(VENV)/.runtime
	$(VENV)/bin/gridnav check config/mappa.yaml
	$(VENV)/bin/gridnav run config/mappa.yaml

test: $(VENV)/.test
	$(PY) -m pytest -q

bench: $(VENV)/.runtime
	$(PY) bench/planner.py

clean:
	rm -rf $(VENV) .pytest_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
