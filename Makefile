PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: run test soak lint typecheck bench clean

$(STAMP): pyproject.toml setup.py
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/roomsense up deployments/smart-room

test: $(STAMP)
	$(VENV)/bin/pytest

# The soak of a whole room (20 object agents, kill -9 of the stores, a router restart), left out of `make test`.
# ROOMSENSE_SOAK_S sets its length in seconds after the room is up (default 60; .ci/run runs 20).
soak: $(STAMP)
	$(VENV)/bin/pytest tests/soak -m soak

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

# mypy reads the three folders under the names they install as (roomsense.protocol, …) through a tree of links.
TYPECHECK := build/typecheck
typecheck: $(STAMP)
	mkdir -p $(TYPECHECK)/roomsense
	for pkg in protocol kqml agents; do ln -sfn ../../../$$pkg $(TYPECHECK)/roomsense/$$pkg; done
	cd $(TYPECHECK) && MYPYPATH=. ../../$(VENV)/bin/mypy --config-file ../../pyproject.toml -p roomsense.protocol -p roomsense.kqml -p roomsense.agents.runtime

bench: $(STAMP)
	for b in bench/*.py; do $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
