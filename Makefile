# bccmesh: `make up` builds everything and runs the service; `make test` runs all the tests.
VENV   ?= .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip
BUILD_REQS := scikit-build-core==0.11.6 nanobind==2.9.2
CORE_SOURCES := $(shell find mesher/src -name '*.cpp' -o -name '*.hpp') CMakeLists.txt pyproject.toml
STAMP  := $(VENV)/.bccmesh-installed

.PHONY: venv build test up bench openapi clean

venv: $(STAMP)

$(PY):
	python3 -m venv $(VENV)
	$(PIP) install -q --upgrade pip

# The install step that CI and the Dockerfile run: build requirements, then the project with
# its test extras, compiled in place (incremental: only changed C++ is rebuilt).
$(STAMP): $(CORE_SOURCES) | $(PY)
	$(PIP) install -q $(BUILD_REQS)
	$(PIP) install -q --no-build-isolation -e '.[test]'
	@touch $(STAMP)

build: venv

test: venv
	$(PY) -m pytest -q -ra

up: venv
	$(VENV)/bin/bccmesh serve

bench: venv
	$(PIP) install -q -e '.[bench]' --no-build-isolation
	$(PY) bench/run.py

openapi: venv
	$(PY) -m service.openapi_export > openapi/openapi.json

clean:
	rm -rf build $(VENV)
