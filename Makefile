# Two commands set everything up on a fresh clone: `make demo` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
OUT    ?= demo_out

.PHONY: demo test bench lint clean chromium arm-gcc bench-embedded fixed-sanitize

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e .
	touch $@

$(VENV)/.installed-test: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e ".[test]"
	touch $@

demo: $(VENV)/.installed
	$(BIN)/halteres demo --out $(OUT)

lint: $(VENV)/.installed-test
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/mypy

test: lint chromium arm-gcc
	$(BIN)/python -m pytest -q -n auto --dist loadfile

# Debian's chromium renders the HTML report in its test (tests/report); where apt is missing the test skips
chromium:
	@command -v chromium >/dev/null 2>&1 || ! command -v apt-get >/dev/null 2>&1 || \
		{ SUDO=$$([ "$$(id -u)" = 0 ] || echo sudo -n); $$SUDO apt-get install -y -q chromium || \
		  { $$SUDO apt-get update -q && $$SUDO apt-get install -y -q chromium; }; } || \
		echo "chromium could not be installed: the report's browser test will skip"

# Debian's gcc-arm-none-eabi cross-compiles the fixed-point core for the emulated Cortex-M4 tests
# (tests/test_fixed_m4.py); where apt is missing those tests skip with the reason
arm-gcc:
	@command -v arm-none-eabi-gcc >/dev/null 2>&1 || ! command -v apt-get >/dev/null 2>&1 || \
		{ SUDO=$$([ "$$(id -u)" = 0 ] || echo sudo -n); \
		  $$SUDO apt-get install -y -q --no-install-recommends gcc-arm-none-eabi libnewlib-arm-none-eabi || \
		  { $$SUDO apt-get update -q && \
		    $$SUDO apt-get install -y -q --no-install-recommends gcc-arm-none-eabi libnewlib-arm-none-eabi; }; } || \
		echo "gcc-arm-none-eabi could not be installed: the emulated Cortex-M4 tests will skip"

bench: $(VENV)/.installed-test
	$(BIN)/halteres bench

# the fixed-point core on the emulated Cortex-M4: bit-exactness, instructions per frame and stage, sizes
bench-embedded: $(VENV)/.installed-test arm-gcc
	$(BIN)/halteres bench embedded

# the host build of the fixed-point core under -fsanitize=undefined,address on every test vector
fixed-sanitize: $(VENV)/.installed-test
	$(BIN)/python -m pytest -q tests/test_fixed_sanitize.py

clean:
	rm -rf $(VENV) $(OUT) build src/*.egg-info .pytest_cache .mypy_cache .ruff_cache
