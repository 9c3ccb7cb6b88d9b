# cctm workspace. `make test` from a fresh clone installs everything it needs:
#   venv   .venv from requirements.lock.txt (skipped when its stamp matches)
#   build  colcon build of src/ into install/
#   lint   ruff check and ruff format --check over the tree (pyproject.toml configures them)
#   test   lint, then pytest tests/ with the install overlay sourced, ROS discovery on loopback,
#          a random ROS_DOMAIN_ID in 1..101 (unless ROS_DOMAIN_ID is set)
#   demo   python -m cctm_sim_driver.demo [--arm $(ARM)]: the live suite, recorded and evaluated
#   demo-offline  python -m cctm_model.cli.sweep: every arm swept, table and PNG, no ROS graph
#   soak   bench/soak.py [--minutes $(MINUTES)]: the suite at 3 x 1 kHz, RSS and latency, into bench/RESULTS.md
#   mutate tools/mutate.sh: mutmut over the pure core against its fast tests (not in `test`);
#          MUTATE_PATHS="lie/se3 inverse/twist" picks the modules, MUTATE_TESTS the test files,
#          MUTATE_JOBS the mutants run at once; survivors not in docs/mutation.md fail it
#   clean  remove build/ install/ log/;  distclean  also .venv
# Variables: VERBOSE=1 (full colcon output), COLCON_ARGS=..., PYTEST_ARGS=..., ARM=..., MINUTES=...

SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
.DEFAULT_GOAL := build

ROOT := $(patsubst %/,%,$(dir $(abspath $(lastword $(MAKEFILE_LIST)))))
VENV := $(ROOT)/.venv
RUN  := $(ROOT)/tools/run_in_env.sh

COLCON_ARGS ?=
PYTEST_ARGS ?=
ARM ?=
MINUTES ?=
ifeq ($(VERBOSE),)
COLCON_EVENTS := --event-handlers status- desktop_notification- terminal_title-
else
COLCON_EVENTS := --event-handlers console_cohesion+ status- desktop_notification- terminal_title-
endif

.PHONY: all venv build lint test demo demo-offline soak sample-bags clean distclean

all: build

# Always run the script: it compares the sha256 stamp and returns at once when it matches.
venv:
	@"$(ROOT)/tools/setup_venv.sh"

# Built against the venv only (never against this workspace's own install/ overlay, even
# when the caller has sourced env.sh). colcon reads ./colcon.meta from the cwd.
build: venv
	@cd "$(ROOT)" && . "$(VENV)/bin/activate" && \
	  env -u COLCON_PREFIX_PATH CMAKE_PREFIX_PATH="$(VENV)" AMENT_PREFIX_PATH="$(VENV)" \
	  flock "$(ROOT)/.build.lock" colcon build --base-paths src --metas ./colcon.meta $(COLCON_EVENTS) $(COLCON_ARGS)
	@# the compiled kernels of the loaded solver and of the tag fit, into numba's cache beside
	@# them (no compiler wait in a node)
	@"$(RUN)" python -c "from cctm_model import statics, estimation; statics.warm_up(); estimation.warm_up()"

# ruff from the venv (pinned in requirements.lock.txt); a finding fails the target.
lint: venv
	@cd "$(ROOT)" && "$(VENV)/bin/ruff" check . && "$(VENV)/bin/ruff" format --check .

test: venv build lint
	@cd "$(ROOT)" && \
	  export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST && \
	  export ROS_DOMAIN_ID="$${ROS_DOMAIN_ID:-$$(( RANDOM % 101 + 1 ))}" && \
	  echo "make test: ROS_DOMAIN_ID=$$ROS_DOMAIN_ID ROS_AUTOMATIC_DISCOVERY_RANGE=$$ROS_AUTOMATIC_DISCOVERY_RANGE" && \
	  "$(RUN)" python -m pytest tests $(PYTEST_ARGS)

demo: venv build
	@cd "$(ROOT)" && export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST && export ROS_DOMAIN_ID="$${ROS_DOMAIN_ID:-$$(( RANDOM % 101 + 1 ))}" && "$(RUN)" python -m cctm_sim_driver.demo $(if $(ARM),--arm $(ARM))

# The offline part only (no ROS graph): every arm swept, a table and a PNG of the backbones.
demo-offline: venv build
	@cd "$(ROOT)" && "$(RUN)" python -m cctm_model.cli.sweep --plot out/demo/backbones.png

# Regenerate the parameter tables of docs/nodes.md from the nodes' ParameterDescriptors
# (tools/gen_nodes_doc.py; tests/test_docs.py fails while they are out of date).
.PHONY: docs
docs: venv build
	@cd "$(ROOT)" && "$(RUN)" python tools/gen_nodes_doc.py

# A benchmark, not a test: the live suite with the regulators at 1 kHz for $(MINUTES) min (default 10),
# RSS of every node and twist latency in the first and last minute, appended to bench/RESULTS.md.
soak: venv build
	@cd "$(ROOT)" && export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST && export ROS_DOMAIN_ID="$${ROS_DOMAIN_ID:-$$(( RANDOM % 101 + 1 ))}" && "$(RUN)" python bench/soak.py $(if $(MINUTES),--minutes $(MINUTES)) $(if $(ARM),--arm $(ARM))

# Regenerate bags/ (the sample bags) by recording simulated sweeps through the live suite.
sample-bags: venv build
	@cd "$(ROOT)" && export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST && export ROS_DOMAIN_ID="$${ROS_DOMAIN_ID:-$$(( RANDOM % 101 + 1 ))}" && "$(RUN)" python -m cctm_sim_driver.sample_bags --out bags

# Mutation testing of the pure core (mutmut, in a scratch copy under out/mutate); slow, so
# not part of `make test`. MUTATE_PATHS, MUTATE_TESTS, MUTATE_JOBS, MUTATE_DIR: tools/mutate.sh.
.PHONY: mutate
mutate: venv build
	@cd "$(ROOT)" && export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST && "$(RUN)" tools/mutate.sh

clean:
	rm -rf "$(ROOT)/build" "$(ROOT)/install" "$(ROOT)/log"

distclean: clean
	rm -rf "$(VENV)"
