# The README's two quick-start commands: `make demo` and `make test`.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: venv demo test lint bench clean sysdeps docs test-unit test-integration test-sitl soak

# constraints.txt: the versions the suite was last green with (ruff, mypy and numpy's stubs
# change what the checks report), so a fresh clone checks what was checked here.
$(BIN)/offboard: pyproject.toml constraints.txt
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]' -c constraints.txt
	touch $(BIN)/offboard

venv: $(BIN)/offboard

demo: venv
	$(BIN)/offboard demo --out out/demo

# System packages the tests need (Debian): headless Chromium + its driver for the dashboard's
# browser test. Installed only when missing and when run as root; otherwise that test skips.
sysdeps:
	@if ! command -v chromium >/dev/null || ! command -v chromedriver >/dev/null; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
	      chromium chromium-driver >/dev/null; \
	  else echo "sysdeps: chromium/chromium-driver missing (not root): browser test skips"; fi; \
	fi

# The docs site: the reference pages are generated from the code, then mkdocs builds strictly.
docs: venv
	$(BIN)/python docs/gen_reference.py
	$(BIN)/mkdocs build --strict --quiet

test: sysdeps venv
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/python docs/gen_reference.py --check
	$(BIN)/mkdocs build --strict --quiet
	$(BIN)/pytest -q -n auto --durations=25

# One tier at a time (tests/conftest.py assigns them): the fast loop while changing code.
test-unit: venv
	$(BIN)/pytest -q -m unit
test-integration: venv
	$(BIN)/pytest -q -m integration
test-sitl: venv
	$(BIN)/pytest -q -m sitl
# Long soaks (marked slow), kept out of `make test`.
soak: venv
	$(BIN)/pytest -q -m slow

bench: venv
	$(BIN)/python -m benchmarks

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache
