# onepedal: every command a new user needs. The project installs itself into .venv.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
OUT ?= out

.PHONY: all setup dev run reproduce test test-c test-py test-docs bench docs docs-html clean

all: run

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# Build and install the package (C core + extension) with the test extras.
setup: $(BIN)/python
	$(BIN)/python -m pip install --quiet ".[test]"

# For work on the core: an editable install whose C core is rebuilt (ninja, build/editable) at the next
# `import onepedal` after an edit, instead of a reinstall. `make setup` installs the normal package again.
dev: $(BIN)/python
	$(BIN)/python -m pip install --quiet "scikit-build-core>=0.10" "nanobind>=2.0" "cmake>=3.18" ninja
	$(BIN)/python -m pip install --quiet --no-build-isolation -Ceditable.rebuild=true -Ceditable.verbose=false \
	  -Cbuild-dir=build/editable -e ".[test]"

# Main job: rerun the paper's study and write the report.
run: setup
	$(BIN)/onepedal reproduce --out $(OUT)

reproduce: run

# C unit tests (ctest, with sanitizers), the API reference (warnings are errors) and the Python suite.
test: setup test-c test-docs test-py

test-c: $(BIN)/python
	$(BIN)/python -m pip install --quiet "cmake>=3.18" ninja
	$(BIN)/cmake -S . -B build/ctest -G Ninja -DONEPEDAL_TESTS=ON -DONEPEDAL_SANITIZE=ON -DCMAKE_BUILD_TYPE=Debug \
	  -DCMAKE_MAKE_PROGRAM=$(abspath $(BIN))/ninja >/dev/null
	$(BIN)/cmake --build build/ctest
	cd build/ctest && $(abspath $(BIN))/ctest --output-on-failure

test-py: setup
	$(BIN)/python -m pytest -q

bench: setup
	$(BIN)/python -m pip install --quiet ".[bench]"
	$(BIN)/python benchmarks/run.py

# Regenerate the pages generated from the schema, the CLI, the stage registry and the API list.
docs: setup
	$(BIN)/python -m onepedal.docs

# The HTML documentation with the API reference -> build/docs-html/index.html (any warning fails it).
docs-html: setup
	$(BIN)/python -m sphinx -E -W --keep-going -q -b html docs build/docs-html

test-docs: docs-html

clean:
	rm -rf build $(OUT) $(VENV)
