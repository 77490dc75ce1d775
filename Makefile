# The README's only two set-up commands: `make demo` and `make test`.
# Each creates .venv when it is missing, installs what it needs, then runs.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
SUDO   := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: demo test install install-test clean-venv

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

# open3d 0.20 links against libusb-1.0 at import time.
$(VENV)/.system-deps: | $(BIN)/python
	@if ! ldconfig -p | grep -q 'libusb-1.0.so.0'; then \
		echo "installing libusb-1.0-0 (needed by open3d)"; \
		$(SUDO) apt-get update -qq && $(SUDO) apt-get install -y -qq libusb-1.0-0; \
	fi
	@touch $@

$(VENV)/.installed: pyproject.toml $(VENV)/.system-deps
	$(BIN)/pip install --quiet -e .
	@touch $@

# The nuScenes devkit is the test oracle; it pins numpy<2, so it goes in with --no-deps and
# the [test] extra carries the packages its detection and data code import.
$(VENV)/.installed-test: pyproject.toml $(VENV)/.installed
	$(BIN)/pip install --quiet -e '.[test]'
	$(BIN)/pip install --quiet --no-deps nuscenes-devkit==1.2.0
	@touch $@

install: $(VENV)/.installed
install-test: $(VENV)/.installed-test

demo: $(VENV)/.installed
	$(BIN)/python scripts/run_experiment.py --config configs/experiment/quick.yaml --out runs/quick

# pytest exits 5 when it collects no tests: that is a broken suite, not a pass.
# Two workers, one per core: most tests are single-threaded; a file's tests stay on one worker, so its
# module fixtures (the tiny recipe's run) are built once. TEST_WORKERS=0 runs them in this process.
TEST_WORKERS ?= 2
test: $(VENV)/.installed-test
	@$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile tests; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "pytest collected no tests: failing"; exit 1; fi; exit $$rc

clean-venv:
	rm -rf $(VENV)
