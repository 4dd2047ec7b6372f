# flexjoint: two commands do everything on a fresh machine (Debian 12, Python 3.11, no ROS).
#   make demo   set up, build, run the hybrid two-stage ILC campaign (10 iterations) on the ROS graph, write a report
#   make test   set up, build, run the test suite
#   make bench  speed figures (graph vs twin vs real time, trainer time)
#   make reproduce-ch5  the seed's ch. 5 arm estimation study (spec 04 §13, 10 seeds, ~20 min)
PYTHON ?= python3
VENV   := .venv
VPY    := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
WS     := ros2_ws
BUILT  := $(WS)/install/.built
SRC    := $(shell find src -name '*.py' -o -name '*.yaml' -o -name 'package.xml' -o -name 'setup.cfg' | sort)
DEMO_ARGS ?= --iterations 10 --disturbances --overwrite

.PHONY: all setup build test demo bench clean reproduce reproduce-ch3 reproduce-ch5

all: test

setup: $(STAMP)
$(STAMP): requirements.txt constraints.txt
	@test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install --disable-pip-version-check -q -r requirements.txt -c constraints.txt
	@touch $@

build: $(BUILT)
$(BUILT): $(STAMP) $(SRC)
	cd $(WS) && ../$(VENV)/bin/colcon --log-base log build --symlink-install --base-paths ../src \
		--event-handlers console_cohesion- 2>&1 | tail -n 3
	@touch $@

test: build
	$(VPY) -m pytest -q

demo: build
	. $(WS)/install/setup.sh && $(WS)/install/flexjoint_ilc/lib/flexjoint_ilc/campaign --name demo $(DEMO_ARGS)

bench: build
	. $(WS)/install/setup.sh && for b in bench/bench_*.py; do $(VPY) $$b || exit 1; done

# Figures from commands: each slot rewrites its docs/results/<name>.json/.md; then
# `python -m flexjoint_sim.results sync` regenerates the blocks in README/docs.
reproduce: reproduce-ch3 reproduce-ch5

reproduce-ch3: build
	. $(WS)/install/setup.sh && nice -n 10 $(WS)/install/flexjoint_estimation/lib/flexjoint_estimation/reproduce \
		--seeds 5 --out estimation_repro --result ch3_estimation --no-plots
	. $(WS)/install/setup.sh && $(VPY) -m flexjoint_sim.results sync

# seed ch. 5 (spec 04 §13): 6-DOF arm load-side estimation study -> docs/results/estimation_arm.{json,md,/}
reproduce-ch5: build
	. $(WS)/install/setup.sh && nice -n 10 $(WS)/install/flexjoint_estimation/lib/flexjoint_estimation/reproduce_arm $(CH5_ARGS)
	. $(WS)/install/setup.sh && $(VPY) -m flexjoint_sim.results sync

clean:
	rm -rf $(WS)/build $(WS)/install $(WS)/log
