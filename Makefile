# bakefarm: `make demo` and `make test` work on a bare Debian 12 machine as root.
SHELL := /bin/bash
.DEFAULT_GOAL := help

VENV      := .venv
PYTHON    := $(VENV)/bin/python
BAKEFARM  := $(VENV)/bin/bakefarm
BUILD_DIR := build/baker-worker
WORKER    := $(BUILD_DIR)/bakefarm-worker
STAMPS    := build/stamps
DEMO_DIR  := out/demo

APT_PACKAGES := glslang-tools build-essential cmake ninja-build pkg-config git python3 python3-venv python3-dev \
  libembree-dev libopenimageio-dev openimageio-tools libopenexr-dev libglm-dev libtbb-dev \
  libtinygltf-dev libtinyobjloader-dev nlohmann-json3-dev libcurl4-openssl-dev libssl-dev libgtest-dev \
  libbenchmark-dev postgresql libllvm19 clang libclang-rt-14-dev libstb-dev clang-format \
  git-lfs docker-compose

.PHONY: help setup build test test-cpp test-python demo bench bench-accuracy clean bench-placement

help:
	@echo "make demo    install what is missing, build, run the farm on an example asset repo: push an edit, see it rebaked and checked in"
	@echo "make test    install what is missing, build, run every test"
	@echo "make bench   benchmarks (not tests)"

# Debian packages: only the missing ones are installed, so a second run is quick.
$(STAMPS)/apt: Makefile
	@mkdir -p $(STAMPS)
	@missing=$$(for p in $(APT_PACKAGES); do dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q "ok installed" || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:" $$missing; \
	  export DEBIAN_FRONTEND=noninteractive; \
	  apt-get update -q && apt-get install -y -q --no-install-recommends $$missing; \
	fi
	@touch $@

$(STAMPS)/venv: scheduler/pyproject.toml services/pyproject.toml tools/pyproject.toml $(STAMPS)/apt
	@mkdir -p $(STAMPS)
	@test -x $(PYTHON) || python3 -m venv $(VENV)
	$(PYTHON) -m pip install -q --upgrade pip
	$(PYTHON) -m pip install -q -e 'scheduler[test,delft]' -e services -e tools
	@touch $@

# npm packages of the KTX2 exporter (scheduler/bakefarm/ktx2: ktx-parse), from its lock file.
KTX2_DIR := scheduler/bakefarm/ktx2
$(STAMPS)/npm: $(KTX2_DIR)/package-lock.json $(STAMPS)/apt
	@mkdir -p $(STAMPS)
	@command -v npm >/dev/null || { export DEBIAN_FRONTEND=noninteractive; apt-get update -q && apt-get install -y -q --no-install-recommends nodejs npm; }
	npm ci --prefix $(KTX2_DIR) --no-audit --no-fund --loglevel=error
	@touch $@

# The dashboard (web/: Vite + TypeScript, its API client generated from services/openapi.yaml)
# built into web/dist, which the scheduler serves at /; Debian's chromium for its browser tests.
WEB_SOURCES := $(shell find web/src web/index.html web/vite.config.ts web/tsconfig.json -type f -not -name schema.d.ts 2>/dev/null)
$(STAMPS)/web: web/package-lock.json services/openapi.yaml $(WEB_SOURCES) $(wildcard docs/results.md docs/results/*) $(STAMPS)/npm
	@mkdir -p $(STAMPS)
	@command -v chromium >/dev/null || { export DEBIAN_FRONTEND=noninteractive; apt-get update -q && apt-get install -y -q --no-install-recommends chromium; }
	npm ci --prefix web --no-audit --no-fund --loglevel=error
	npm run --prefix web build --silent
	@touch $@

# SeaweedFS from the Go module proxy: the real S3-compatible server of the S3 tests
# (tests/farm/s3kit.py). Built inside its module's folder in the module cache (its go.mod has
# replace directives, which `go install pkg@version` refuses): about 8 CPU-minutes, once per version.
SEAWEEDFS_VERSION := v0.0.0-20261109003541-7506e5f91cd6
WEED := build/tools/weed
$(STAMPS)/seaweedfs-$(SEAWEEDFS_VERSION): | $(STAMPS)/apt
	@mkdir -p $(STAMPS) build/tools
	@command -v go >/dev/null || { echo "make: Go (go1.26) is needed to build SeaweedFS, the S3 server of the tests"; exit 1; }
	@echo "building SeaweedFS $(SEAWEEDFS_VERSION) (the tests' S3 server; a few minutes, once)"
	dir=$$(go mod download -json github.com/seaweedfs/seaweedfs@$(SEAWEEDFS_VERSION) | grep '"Dir"' | cut -d'"' -f4) && \
	  cd "$$dir" && GOFLAGS="-mod=mod -buildvcs=false" go build -trimpath -o $(abspath $(WEED)) ./weed
	@touch $@

setup: $(STAMPS)/apt $(STAMPS)/venv $(STAMPS)/npm $(STAMPS)/web $(STAMPS)/seaweedfs-$(SEAWEEDFS_VERSION)

build: setup
	@test -f $(BUILD_DIR)/build.ninja || cmake -S baker-worker -B $(BUILD_DIR) -G Ninja -DCMAKE_BUILD_TYPE=Release
	cmake --build $(BUILD_DIR)

test-cpp: build
	cd $(BUILD_DIR) && ctest --output-on-failure -j2

# The worker's C++ against baker-worker/.clang-format (whitespace only: the config never sorts
# includes, rewraps comments or splits strings). Skipped with a note where clang-format is missing.
.PHONY: format-check-cpp
format-check-cpp: $(STAMPS)/apt
	@command -v clang-format >/dev/null || { echo "format-check-cpp: clang-format is not installed (make setup installs it)"; exit 1; }
	@find baker-worker/src -name '*.cpp' -o -name '*.h' | sort | xargs clang-format --dry-run -Werror && echo "clang-format: baker-worker/src is formatted"

# One pytest process per core (pytest-xdist): the farm tests wait on leases and servers as much
# as they compute, and each process starts its own PostgreSQL cluster on its own port. The temp
# folder is the checkout's own: pytest prunes /tmp/pytest-of-USER, which other sessions share.
# --dist loadscope keeps a module on one process: its module fixtures (a farm, a repository)
# are made once, and tests that build on the state an earlier test left see it.
TEST_PROCESSES ?= $(shell nproc)
# outside the checkout (a test's "not a repository" folder must not sit inside this git tree),
# one per checkout
PYTEST_TMP := /tmp/bakefarm-pytest-$(shell echo $(CURDIR) | sha1sum | cut -c1-12)
test-python: build
	BAKEFARM_WORKER=$(abspath $(WORKER)) $(PYTHON) -m pytest -q -n $(TEST_PROCESSES) --dist loadscope --durations=25 \
	  --basetemp=$(PYTEST_TMP) scheduler/tests tests

# The import contracts of .importlinter: the core package (bakefarm) never imports the service.
.PHONY: lint-imports
lint-imports: setup
	$(VENV)/bin/lint-imports --no-cache

# ruff (config: ruff.toml) over every Python folder: zero findings.
.PHONY: lint-python
lint-python: setup
	$(VENV)/bin/ruff check scheduler services tools tests fuzz

test: lint-imports lint-python format-check-cpp test-cpp test-python fuzz-smoke

# The example asset repo as a bare remote + clone, the farm (SQLite, local store, 2 workers)
# watching it, an artist's edit pushed, exactly the affected products rebaked and checked in
# (tools/bakefarm_tools/demo.py).
demo: build
	rm -rf $(DEMO_DIR)
	BAKEFARM_WORKER=$(abspath $(WORKER)) $(PYTHON) -m bakefarm_tools.demo --dir $(DEMO_DIR)

bench: build
	BAKEFARM_WORKER=$(abspath $(WORKER)) $(PYTHON) -m bakefarm_tools.bench

# The farm: simulated workers' lease -> heartbeat -> result cycles on SQLite and PostgreSQL, farm overhead.
bench-farm: build
	BAKEFARM_WORKER=$(abspath $(WORKER)) $(PYTHON) -m bakefarm_tools.bench farm

# Chaos: a farm bake under worker and scheduler kills, stops past the lease, a full store and racing human pushes, against the fault-free run.
bench-chaos: build
	BAKEFARM_WORKER=$(abspath $(WORKER)) $(PYTHON) -m bakefarm_tools.bench chaos

# Speed against accuracy (docs/results/accuracy-*.md): baker vs Mitsuba, estimators, simplifications, stability.
bench-accuracy: build
	BAKEFARM_WORKER=$(abspath $(WORKER)) $(PYTHON) -m bakefarm_tools.bench.accuracy

clean:
	rm -rf build out

# Level placement study + memory comparison (docs/results.md); about 35 minutes on 2 cores.
bench-placement: build
	BAKEFARM_WORKER=$(abspath $(WORKER)) $(PYTHON) -m bakefarm_tools.placement_study --out out/placement-study --samples 512 --threads 2

# Fuzzing of the parsers that take outside input (docs/fuzzing.md): atheris for the Python ones,
# libFuzzer (clang, ASan + UBSan) for the worker's glTF loading, in its own build dir.
FUZZ_BUILD   := build/fuzz
FUZZ_SECONDS ?= 300
.PHONY: fuzz-build fuzz-smoke fuzz
fuzz-build: setup
	@test -f $(FUZZ_BUILD)/build.ninja || cmake -S fuzz/cpp -B $(FUZZ_BUILD) -G Ninja -DCMAKE_CXX_COMPILER=clang++
	cmake --build $(FUZZ_BUILD)

# Bounded (a fixed number of executions per harness from the committed seeds), in make test.
fuzz-smoke: fuzz-build
	$(PYTHON) fuzz/run.py --smoke

# The long run: FUZZ_SECONDS per harness, one at a time, keeping its finds in build/fuzz/work.
fuzz: fuzz-build
	$(PYTHON) fuzz/run.py --seconds $(FUZZ_SECONDS)
