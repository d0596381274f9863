# The two commands of the README: `make demo` and `make test`.
# Each creates .venv when missing, installs taskpose with what it needs
# (system libraries included), then runs.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.taskpose-installed
# Debian packages only the tests need: the report's browser test (tests/test_report_browser.py)
TEST_DEBS := chromium chromium-driver
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: demo test test-all bench env clean task-models

$(STAMP): pyproject.toml scripts/system-deps.sh
	bash scripts/system-deps.sh
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e ".[test]"
	$(BIN)/python scripts/warm_kernels.py
	touch $(STAMP)

env: $(STAMP)

demo: $(STAMP)
	$(BIN)/taskpose demo --out out

test: $(STAMP)
	bash scripts/system-deps.sh $(TEST_DEBS)
	$(BIN)/python -m pytest -q -m "not slow"

test-all: $(STAMP)
	bash scripts/system-deps.sh $(TEST_DEBS)
	$(BIN)/python -m pytest -q

# Regenerate the shipped task models: 3,300 simulated samples per task, both fits and their
# validations (about 1.5 hours on 2 cores; resumable).
task-models: $(STAMP)
	bash scripts/make_task_models.sh 3300

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) out build *.egg-info src/*.egg-info
