# `make run` and `make test` are all a fresh machine needs: both create the virtual
# environment when it is missing and reinstall only when pyproject.toml changed.
VENV   := .venv
PYTHON := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
PLAN   ?= fixtures/plans/acceptance.toml
PROFILE ?= fixtures/units/good.toml

.PHONY: run test perf lint clean

$(STAMP): pyproject.toml
	test -x $(PYTHON) || python3 -m venv $(VENV)
	$(PYTHON) -m pip install -q --upgrade pip
	$(PYTHON) -m pip install -q -e '.[test]'
	touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/northbench run $(PLAN) --emulate --profile $(PROFILE)

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

test: lint
	$(VENV)/bin/pytest -q

perf: $(STAMP)
	@for bench in benchmarks/*_perf.py; do \
		echo "== $$bench"; $(PYTHON) $$bench || exit 1; \
	done

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .hypothesis
