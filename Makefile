# bccmesh: `make up` builds everything and runs the service; `make test` runs all the tests.
VENV   ?= .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip
BUILD_REQS := scikit-build-core==0.11.6 nanobind==2.9.2
CORE_SOURCES := $(shell find mesher/src -name '*.cpp' -o -name '*.hpp') mesher/option_table.py CMakeLists.txt pyproject.toml
STAMP  := $(VENV)/.bccmesh-installed

.PHONY: venv build test up bench openapi lock clean

venv: $(STAMP)

$(PY):
	python3 -m venv $(VENV)
	$(PIP) install -q --upgrade pip

# The install step that CI and the Dockerfile run: build requirements, then the project with
# its test extras, compiled in place (incremental: only changed C++ is rebuilt); every version
# from requirements.lock.
LOCK := requirements.lock
$(STAMP): $(CORE_SOURCES) $(LOCK) | $(PY)
	$(PIP) install -q -c $(LOCK) $(BUILD_REQS)
	$(PIP) install -q -c $(LOCK) --no-build-isolation -e '.[test]'
	@touch $(STAMP)

# requirements.lock anew: the newest versions within pyproject.toml's ranges
UV := uv==0.13.15
lock: | $(PY)
	$(PIP) install -q $(UV)
	$(VENV)/bin/uv pip compile pyproject.toml --extra test --no-header -q -o $(LOCK).new
	{ sed -n '1,2p' $(LOCK); cat $(LOCK).new; } > $(LOCK).tmp && rm $(LOCK).new && mv $(LOCK).tmp $(LOCK)

build: venv

test: venv
	$(PY) -m pytest -q -ra

up: venv
	$(VENV)/bin/bccmesh serve

# The peers, each on its own: one that cannot be installed here (no wheel, no CGAL headers for
# pygalmesh) is left out and its rows in the table say "not installed".
BENCH_PEERS := 'tetgen>=0.6' 'gmsh>=4.12' 'wildmeshing>=0.4'
BENCH_ARGS ?=

bench: venv
	$(PIP) install -q 'psutil>=5.9'
	@for p in $(BENCH_PEERS); do $(PIP) install -q "$$p" || echo "bench: $$p not installed"; done
	@if $(PY) -c 'import pygalmesh' 2>/dev/null; then :; \
	elif [ -d /usr/include/CGAL ] && [ -d /usr/include/eigen3 ]; then \
	  nice $(PIP) install -q 'pygalmesh>=0.10' || echo "bench: pygalmesh not installed"; \
	else echo "bench: pygalmesh not installed (needs apt-get install libcgal-dev libeigen3-dev)"; fi
	$(PY) bench/run.py $(BENCH_ARGS)

openapi: venv
	$(PY) -m service.openapi_export > openapi/openapi.json

clean:
	rm -rf build $(VENV)
