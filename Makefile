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

# Until the co-design study lands (issue 7) the demo runs the stages that exist, end to end on
# the CPU: print files and the MuJoCo model of the task-1 design d1* (Tab. XII).
demo: install
	$(VENV)/bin/dogger export --design d1star --out runs/demo/d1star/print --force
	$(VENV)/bin/dogger mjcf --design d1star --out runs/demo/d1star/mjcf --force

test: install
	$(PY) -m pytest -q

clean:
	rm -rf build runs .pytest_cache
