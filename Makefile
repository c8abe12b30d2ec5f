# Two entry points for a fresh machine: `make demo` and `make test`.
# Both create .venv and install what they need.

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
# The suite runs in two workers, a test file each at a time (a file's tests share their
# fixtures and, for the network namespaces, their addresses): about half the time of one.
TEST_WORKERS ?= 2

.PHONY: demo test bench check clean .sysdeps brick-program

$(VENV)/.runtime: pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "Python >= 3.11 is needed")'
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install -q --disable-pip-version-check -e .
	# Compile the planner's JIT kernels once here, not at a mission's start.
	$(PY) -c 'from common.wavefront import warm_up; warm_up()'
	touch $@

$(VENV)/.test: $(VENV)/.runtime
	$(PIP) install -q --disable-pip-version-check -e '.[test]'
	touch $@

# System packages the tests use: iproute2 (ip netns) for the multi-host test,
# Debian's chromium for the live page's browser test, openssl for the TLS secured mode, tmux
# for the terminal teleop's test, nbc (the NXT's NBC/NXC compiler) to build the program the
# host runs on the brick and check the shipped one is its source's.
.sysdeps:
	@need=""; \
	command -v ip >/dev/null 2>&1 || need="$$need iproute2"; \
	command -v chromium >/dev/null 2>&1 || need="$$need chromium"; \
	command -v openssl >/dev/null 2>&1 || need="$$need openssl"; \
	command -v tmux >/dev/null 2>&1 || need="$$need tmux"; \
	command -v nbc >/dev/null 2>&1 || need="$$need nbc"; \
	if [ -n "$$need" ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q $$need; \
	  else echo "missing:$$need (not root: the tests that need them will skip)"; fi; \
	fi

demo: $(VENV)/.runtime
	$(VENV)/bin/gridnav check config/mappa.yaml
	$(VENV)/bin/gridnav run config/mappa.yaml --out out/demo --report out/demo/report.json
	@echo "outputs: out/demo/map.png (the map drawn), out/demo/run.mp4 (the video), out/demo/report.json (the run), out/demo/logs/ (each role's log)"

test: $(VENV)/.test .sysdeps
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile

bench: $(VENV)/.runtime
	$(PY) bench/planner.py
	$(PY) bench/sim.py
	$(PY) bench/mission.py

# The program the host runs on the brick (common/brick_program/): rebuild it after editing
# its source; a test checks the shipped executable is what its source compiles to.
brick-program: .sysdeps
	nbc -O=common/brick_program/edges.rxe common/brick_program/edges.nbc

clean:
	rm -rf $(VENV) .pytest_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
