PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
OUT ?= out/demo

.PHONY: demo test check install install-test clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade pip >/dev/null

install: $(BIN)/python
	$(BIN)/python -m pip install -e . >/dev/null

install-test: $(BIN)/python
	$(BIN)/python -m pip install -e '.[test]' >/dev/null

demo: install
	$(BIN)/micronav run --out $(OUT) --force

# the whole suite; under CI=true chromium must install and no test may skip (tests/conftest.py)
test: install-test
	@bash scripts/ensure_chromium.sh
	$(BIN)/python -m pytest -q

# the quick tier for the edit loop (under a minute): every test but those tests/conftest.py
# marks slow; `make test` still runs them. It reinstalls only when pyproject.toml changed.
check: $(VENV)/.installed-test
	$(BIN)/python -m pytest -q -m "not slow"

$(VENV)/.installed-test: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -e '.[test]' >/dev/null
	@touch $@

clean:
	rm -rf $(VENV) out .pytest_cache
