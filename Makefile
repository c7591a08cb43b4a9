# Two commands do everything on a fresh machine: `make run` and `make test`.
# Each sets up what is missing (.venv, pinned dependencies, the colcon
# build of ros2_ws) and skips what is already done.

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMPS := $(VENV)/.stamps
PKG_FILES := $(wildcard src/*/package.xml src/*/setup.py src/*/setup.cfg)

.PHONY: setup run test soak-test lint fuzz bench experiments clean

setup: $(STAMPS)/mtd $(STAMPS)/kernels $(STAMPS)/colcon $(STAMPS)/iproute2 $(STAMPS)/chromium

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMPS)/deps: requirements.txt | $(BIN)/python
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements.txt
	@mkdir -p $(STAMPS) && touch $@

$(STAMPS)/mtd: pyproject.toml $(STAMPS)/deps
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	@touch $@

# numba's on-disk cache of the compiled kernels (mtd_core.jit), filled once for the sources as they are, so that
# no run or test process compiles at its first step; numba itself recompiles a kernel whose source changed.
$(STAMPS)/kernels: $(STAMPS)/mtd $(wildcard src/mtd_core/mtd_core/*.py src/mtd_core/mtd_core/algorithms/*.py)
	$(BIN)/python -m mtd_core.compile
	@touch $@

$(STAMPS)/colcon: $(PKG_FILES) $(STAMPS)/deps
	cd ros2_ws && AMENT_PREFIX_PATH=$(CURDIR)/$(VENV) ../$(BIN)/colcon --log-base log build \
		--symlink-install > log-colcon.txt 2>&1 || { cat log-colcon.txt; exit 1; }
	@touch $@

# tests/test_netns.py makes hosts out of network namespaces with ip and tc (iproute2) and unshare (util-linux).
# As root (CI on a clean machine) iproute2 is installed if ip or tc is missing; anyone else gets a note and
# those tests skip. The stamp is made only once both are there, so a machine without them is asked again.
$(STAMPS)/iproute2: | $(BIN)/python
	@if ! command -v ip >/dev/null || ! command -v tc >/dev/null; then \
		if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
			echo 'installing iproute2 (ip, tc) for tests/test_netns.py'; \
			DEBIAN_FRONTEND=noninteractive apt-get -qq update && \
			DEBIAN_FRONTEND=noninteractive apt-get -qq install -y --no-install-recommends iproute2 >/dev/null; \
		else \
			echo 'no ip or tc (package iproute2) and no root apt-get to install it: tests/test_netns.py will skip'; \
		fi; \
	fi
	@if command -v ip >/dev/null && command -v tc >/dev/null; then mkdir -p $(STAMPS) && touch $@; fi

# tests/test_report_html.py loads `mtd report --html` pages in headless Chromium, driven by Playwright (pinned in
# requirements.txt) but never Playwright's own browser download: it launches Debian's chromium package. As root
# it is installed here when missing (about 350 MB, a minute); anyone else gets a note and that test skips (under
# CI=true it fails instead). As for iproute2, the stamp is made only once chromium is there.
$(STAMPS)/chromium: | $(BIN)/python
	@if ! command -v chromium >/dev/null; then \
		if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
			echo 'installing chromium (headless browser) for tests/test_report_html.py'; \
			DEBIAN_FRONTEND=noninteractive apt-get -qq update && \
			DEBIAN_FRONTEND=noninteractive apt-get -qq install -y --no-install-recommends chromium >/dev/null; \
		else \
			echo 'no chromium and no root apt-get to install it: tests/test_report_html.py will skip its browser tests'; \
		fi; \
	fi
	@if command -v chromium >/dev/null; then mkdir -p $(STAMPS) && touch $@; fi

run: setup
	$(BIN)/mtd launch --scenario standard --case unknown --algorithm sj --steps 1000 --seed 1

# The suite runs in TEST_WORKERS worker processes side by side (pytest-xdist): most of its time is DDS runs and
# processes that wait (timeouts, starts, lockstep), so more workers than cores. --dist loadgroup keeps the modules
# of tests/conftest.py's ONE_WORKER on one worker each.
TEST_WORKERS ?= 4
test: setup
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q --durations=25 -m 'not soak' -n $(TEST_WORKERS) --dist loadgroup tests

# The soak's quick mode and the faults under load (tests/test_soak.py), apart from `make test`: minutes each.
soak-test: setup
	$(BIN)/python -m pytest -q -m soak tests/test_soak.py

lint: setup
	$(BIN)/ruff check .

# The fuzz tests with the nightly profile (thousands of fresh examples a property), within FUZZ_BUDGET seconds
# shared among the properties (tests/fuzz_budget.py), at the lowest priority; one line a property at the end:
# examples run, failing, seconds.
FUZZ_BUDGET ?= 1800
fuzz: setup
	MTD_FUZZ_BUDGET=$(FUZZ_BUDGET) HYPOTHESIS_PROFILE=nightly PYTHONPATH=tests nice -n 19 \
		$(BIN)/python -m pytest -q -p fuzz_budget tests/test_fuzz.py

bench: setup
	$(BIN)/python benchmarks/engine_speed.py

clean:
	rm -rf $(VENV) ros2_ws/build ros2_ws/install ros2_ws/log
