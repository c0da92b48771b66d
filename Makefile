# halfcar_ros: set-up, build, demo, tests and benchmarks. Every target works from a fresh clone.
SHELL := /bin/bash
.DEFAULT_GOAL := demo

VENV     := .venv
PY       := $(VENV)/bin/python
STAMP    := $(VENV)/.installed
BUILT    := install/.built
# Keep DDS on this machine and away from other runs (doc/development.md, "Networking").
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export RMW_IMPLEMENTATION ?= rmw_fastrtps_cpp
export PYTHONDONTWRITEBYTECODE := 1
export MPLBACKEND := Agg

SCENARIO ?= seed
MODE     ?= lockstep
# runs/demo for the default demo; runs/demo_<scenario>_<mode> for any other, so one demo never replaces another
DEMO_OUT ?= runs/$(if $(and $(filter seed,$(SCENARIO)),$(filter lockstep,$(MODE))),demo,demo_$(basename $(notdir $(SCENARIO)))_$(MODE))
SOURCES  := $(shell find halfcar_ros config -type f \( -name '*.py' -o -name '*.yaml' -o -name '*.csv' -o -name '*.xml' \) 2>/dev/null) setup.py setup.cfg package.xml

.PHONY: setup build demo test test-loaded bench sweep clean link-tools

setup: $(STAMP) link-tools
# ip, tc and nft for the emulated two-host link (Debian packages; one line when installing)
link-tools:
	@scripts/install_link_tools.sh
$(STAMP): requirements.txt requirements-test.txt
	@python_exe=$$(scripts/find_python.sh) || exit 1; \
	echo "[setup] creating $(VENV) with $$python_exe ($$($$python_exe --version))"; \
	[ -x $(PY) ] || $$python_exe -m venv $(VENV) || { echo "error: '$$python_exe -m venv' failed; on Debian install python3-venv" >&2; exit 1; }
	@echo "[setup] installing pinned packages (requirements.txt, requirements-test.txt)"
	@$(PY) -m pip install --disable-pip-version-check --progress-bar off -r requirements.txt -r requirements-test.txt 2>&1 \
	    | grep --line-buffered -E "^(Collecting|Installing|Successfully|ERROR)" || true
	@$(PY) -c "import rclpy, std_msgs.msg, numpy, mcap, rosbags, matplotlib" || { echo "error: the virtual environment is incomplete; remove .venv and run make again" >&2; exit 1; }
	@touch $(STAMP)

build: $(BUILT)
$(BUILT): $(STAMP) $(SOURCES)
	@echo "[build] colcon build -> install/"
	@mkdir -p log && source $(VENV)/bin/activate && colcon build --base-paths . --build-base build --install-base install \
	    --event-handlers console_direct- summary- > log/colcon_build.txt 2>&1 \
	    || { mkdir -p log; cat log/colcon_build.txt; echo "error: colcon build failed" >&2; exit 1; }
	@touch $(BUILT)

demo: $(BUILT)
	@source $(VENV)/bin/activate && source install/setup.bash && \
	    python -m halfcar_ros.cli.demo --scenario "$(SCENARIO)" --mode "$(MODE)" --out "$(DEMO_OUT)"

test: $(BUILT) link-tools
	@source $(VENV)/bin/activate && source install/setup.bash && \
	    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST python -m pytest -q test

# The whole suite beside two CPU hogs (normal-priority busy loops, one per core), which the target
# starts and stops itself, also when the suite fails or is interrupted.
HOGS ?= 2
test-loaded: $(BUILT) link-tools
	@source $(VENV)/bin/activate && source install/setup.bash && \
	    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST python -m halfcar_ros.bench.hogs $(HOGS) -- python -m pytest -q test

bench: $(BUILT)
	@source $(VENV)/bin/activate && source install/setup.bash && python -m halfcar_ros.bench --out bench

clean:
	rm -rf build install log runs

# The default study (config/sweep_study.yaml, ~2000 scenarios x 3 controllers) on a local Dask cluster;
# its summary becomes doc/claims.md's tables (scripts/update_claims.py).
SWEEP_OUT ?= runs/sweep
sweep: $(BUILT)
	@source $(VENV)/bin/activate && source install/setup.bash && \
	    python -m halfcar_ros.cli.sweep config/sweep_study.yaml --out "$(SWEEP_OUT)" && \
	    python scripts/update_claims.py "$(SWEEP_OUT)/summary.md" doc/claims.md
