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

# The main job: the quick co-design study on the CPU with the packaged GPU-trained universal policy
# (select a design per task, evaluate, print files, MJCF, bundle, report).
demo: install
	$(VENV)/bin/dogger study run codesign/studies/quick.toml --out runs/demo

# Two pytest-xdist workers (CI has 2 cores; most of the suite's time is single-threaded XLA
# compilation), whole files per worker so a module's expensive fixture is built once, and the tests
# of the shared smoke study on one worker (the groups: tests/conftest.py).
# `make test WORKERS=0` runs in one process.
WORKERS ?= 2
test: install
	$(PY) -m pytest -q --durations=15 $(if $(filter 0,$(WORKERS)),,-n $(WORKERS) --dist loadgroup)

clean:
	rm -rf build runs .pytest_cache
