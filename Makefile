# `make demo` and `make test` are the two set-up commands of the README.
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
PYTHON ?= python3

.PHONY: install demo test bench clean

install: $(STAMP)

# Idempotent: the stamp is newer than the files that pin the environment.
$(STAMP): pyproject.toml requirements.lock
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -c requirements.lock -e '.[all,dev]'
	touch $(STAMP)

# The main job: a co-design study on the CPU (smoke scale: train, select, evaluate, print files,
# bundle, report). A policy trained for minutes on a CPU does not walk; see README.
demo: install
	$(VENV)/bin/dogger study run codesign/studies/smoke.toml --out runs/demo

test: install
	$(PY) -m pytest -q

clean:
	rm -rf build runs .pytest_cache
