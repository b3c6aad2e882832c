# dcreact_ros: set-up, tests and the paper's demo, from nothing.
#   make test   create .venv (requirements.lock + this package, editable), then lint and every test
#   make lock   resolve requirements.txt again into requirements.lock (after editing requirements.txt)
#   make test-unit  the unit layer only (no DDS, under a minute)
#   make demo   create .venv, then run the paper's Sec. IV simulation study end to end
#   make lint   ruff check + ruff format --check
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.dcreact-installed
PYTEST_ARGS ?=
# Test processes (pytest-xdist) for each layer: every test claims a ROS domain of its own, and lockstep results
# do not depend on the machine's load, so two run side by side on the 2-core machines. The integration layer's
# in-process nodes keep the nodes' wall-clock timeouts and liveliness leases (0.5 s); it runs in two processes
# since the controller judges every other supervision check however late its executor is (2026-12-18: beside
# two CPU hogs, a machine at half speed, 10 of 10 runs green in 124 to 141 s, where 2 of 4 had failed before on a
# killed observer's FAULT coming 3 s late; alone, beside two hogs, 3 min 46 s). 0 = one process.
PYTEST_JOBS ?= 2

.PHONY: venv lock bytecode test test-unit soak lint format demo clean

venv: $(STAMP)

# Rebuilt only when the locked requirements or the package metadata change.
$(STAMP): requirements.lock setup.py setup.cfg package.xml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	@# Exactly the lock, without resolving it again (measured on a new venv: 21 s, against 30 s resolving
	@# requirements.txt); pip check fails for a lock that misses a dependency. pip compiles the bytecode one file
	@# at a time; compileall does it on every core (measured: 41 s for pip alone, 25 + 8 s this way).
	$(BIN)/python -m pip install --quiet --no-compile --no-deps -r requirements.lock
	$(BIN)/python -m pip check
	$(BIN)/python -m pip install --quiet --no-compile --no-deps --no-build-isolation -e .
	$(BIN)/python -m compileall -q -j 0 $(VENV)/lib
	touch $@

# Every distribution requirements.txt resolves to, pinned (tools/lock_requirements.py).
lock:
	$(PYTHON) tools/lock_requirements.py

lint: venv
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: venv
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

test: venv lint bytecode
ifeq ($(strip $(PYTEST_ARGS)),)
	@# Both layers run whatever the first gives, unless it was interrupted or could not run (exit code > 1).
	$(BIN)/python -m pytest -n $(PYTEST_JOBS) test/integration; first=$$?; [ $$first -le 1 ] || exit $$first; \
	$(BIN)/python -m pytest -n $(PYTEST_JOBS) test/unit test/system; second=$$?; \
	[ $$first -eq 0 ] && [ $$second -eq 0 ]
else
	@# A selection of one's own (files, -k, -x, ...): one pytest, in one process.
	$(BIN)/python -m pytest $(PYTEST_ARGS)
endif

# The package's bytecode, written once: with PYTHONDONTWRITEBYTECODE set (as on these machines) every node
# process would otherwise compile the package again (measured: 35 to 70 ms per process).
bytecode: venv
	$(BIN)/python -m compileall -q -j 0 dcreact_ros sim_bridge test/helpers

# The unit layer alone (no DDS), for the edit loop: under a minute.
test-unit: venv
	$(BIN)/python -m pytest -n $(PYTEST_JOBS) test/unit $(PYTEST_ARGS)

# The long versions of the reliability tests (10 minutes of noisy free motion, every fault at length).
soak: venv
	$(BIN)/python -m pytest -m soak --timeout=3600 $(PYTEST_ARGS)

# The paper's Sec. IV study end to end: three runs of the whole suite, bags, figures, metrics, report.
demo: venv bytecode
	rm -rf out/sim_sec4
	$(BIN)/dcreact run sim_sec4 --out out/sim_sec4
	@echo "report: out/sim_sec4/report.md"

clean:
	rm -rf $(VENV) build install log .pytest_cache
