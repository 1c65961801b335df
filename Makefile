# Two commands do all setup on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean browser

# torch 2.13.0 (CPU build, on this machine's disk) goes in first, so that no dependency range
# pulls a multi-GB CUDA build. An editable install does not carry the wheel's start-up hook that
# registers eqa/EmbodiedQA-v0 with Gymnasium (setup.py), so it is copied into site-packages.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	cp src/eqa-gymnasium.pth "$$($(BIN)/python -c 'import sysconfig; print(sysconfig.get_path("purelib"))')/"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/eqa demo

# ruff for style; import-linter for the layers contract in pyproject.toml (function-level
# imports included): no stage imports a stage above it; mypy for the dataset's typed records.
lint: $(STAMP)
	$(BIN)/ruff check src tests
	$(BIN)/ruff format --check src tests
	$(BIN)/lint-imports
	$(BIN)/mypy

# The web app's tests drive Debian's chromium with Playwright (Playwright's own browser download
# cannot work offline): installed from the Debian archive when missing.
SUDO := $(if $(filter 0,$(shell id -u)),,sudo)
browser:
	@command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 || \
	  ($(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq \
	    --no-install-recommends chromium)

# The Khronos glTF-Validator (npm) checks the house GLB in the tests, where node is installed.
VALIDATOR := $(VENV)/node/node_modules/gltf-validator
$(VALIDATOR):
	@if command -v npm >/dev/null 2>&1; then \
	  mkdir -p $(VENV)/node && npm install --prefix $(VENV)/node --no-audit --no-fund --silent gltf-validator; \
	else echo "npm not found: the glTF validator test will be skipped"; fi

test: lint browser $(VALIDATOR)
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[bench]'
	$(BIN)/eqa bench houses --json
	$(BIN)/eqa bench sim --json

clean:
	rm -rf $(VENV) demo_out .pytest_cache .ruff_cache
