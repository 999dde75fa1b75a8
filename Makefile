# Two commands do everything on a fresh machine:
#   make study   - set up .venv and run the main job (report in reports/main/)
#   make test    - set up .venv and run the test suite
# Both install the exact versions in requirements.lock (every transitive dependency,
# the set the test suite passed with). `make lock` refreshes it from the newest versions
# pyproject.toml allows; `make test-latest` runs the suite on those without touching it.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
LOCK   := requirements.lock
LATEST := .venv-latest

.PHONY: study test test-latest lock bench lint clean

$(STAMP): pyproject.toml $(LOCK)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --disable-pip-version-check --no-compile -r $(LOCK)
	$(BIN)/python -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e .
	$(BIN)/python -m pip check
	# the bytecode (pip's would take one core, and the libraries' test folders): every core, none
	$(BIN)/python -m compileall -q -j 0 -x '/tests/' $(VENV)/lib >/dev/null
	$(BIN)/python -m smo.warmup --jobs 2  # compile the numba kernel once, at install (cached on disk), on two cores
	touch $(STAMP)

study: $(STAMP)
	$(BIN)/smo-tune study --out reports/main

# the project's bytecode first (PYTHONDONTWRITEBYTECODE=1 would recompile it in every child)
test: $(STAMP)
	$(BIN)/python -m compileall -q -j 0 models smo tuning studies tests >/dev/null
	$(BIN)/python -m pytest

# the newest versions pyproject.toml allows, in a venv of their own
$(LATEST)/.installed: pyproject.toml
	rm -rf $(LATEST)
	$(PYTHON) -m venv $(LATEST)
	$(LATEST)/bin/python -m pip install -q --disable-pip-version-check --upgrade pip setuptools
	$(LATEST)/bin/python -m pip install -q --disable-pip-version-check -e '.[test]'
	touch $@

test-latest:
	rm -f $(LATEST)/.installed
	$(MAKE) $(LATEST)/.installed
	$(LATEST)/bin/python -m pip freeze --all --exclude-editable --exclude smo-tune
	$(LATEST)/bin/python -m pytest -p no:cacheprovider

# refresh the lock from the newest versions (run `make test` on it before committing)
lock: $(LATEST)/.installed
	{ echo "# Exact versions of every dependency, transitive ones included (make lock)."; \
	  echo "# Installed by make study / make test; generated $$(date -u +%F) on Python $$($(LATEST)/bin/python -c 'import platform; print(platform.python_version())')."; \
	  $(LATEST)/bin/python -m pip freeze --all --exclude-editable --exclude smo-tune; \
	} > $(LOCK).tmp
	mv $(LOCK).tmp $(LOCK)

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

clean:
	rm -rf $(VENV) $(LATEST) .cache reports
