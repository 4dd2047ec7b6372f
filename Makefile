# flexjoint: two commands do everything on a fresh machine (Debian 12, Python 3.11, no ROS).
#   make demo   set up, build, run the hybrid two-stage ILC campaign (10 iterations) on the ROS graph, write a report
#   make test   set up, build, run the test suite
#   make bench  speed figures (graph vs twin vs real time, trainer time) -> docs/results/bench_*
#   make reproduce   every figure README and docs quote -> docs/results/, then the documents' tables
#                    (per chapter: reproduce-ch2, -ch3, -ch4, -ch5, -ch6, -ch7, -ch8, -ch8-load, -ch9, -ch9-rounding,
#                    -ch9-map, -ch9-load-friction, -fanuc, -ident; then `make docs-sync`)
#   make test-stress the graph tests under two busy-loop CPU hogs
#   make lint   ament_flake8 + ament_pep257 of every package under colcon test (make test runs it)
#   make test-jazzy-deps  the unit tests in a second venv with Ubuntu 24.04's numpy / scipy, no numba, no filterpy
PYTHON ?= python3
VENV   := .venv
VPY    := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
WS     := ros2_ws
BUILT  := $(WS)/install/.built
SRC    := $(shell find src -name '*.py' -o -name '*.yaml' -o -name 'package.xml' -o -name 'setup.cfg' | sort)
DEMO_ARGS ?= --iterations 10 --disturbances --overwrite

.PHONY: all setup build test test-stress lint test-jazzy-deps demo bench clean reproduce reproduce-ch2 \
	reproduce-ch3 reproduce-ch4 reproduce-ch5 reproduce-ch6 reproduce-ch7 reproduce-ch8 reproduce-ch8-load reproduce-ch9 reproduce-ch9-rounding reproduce-ch9-map reproduce-ch9-load-friction reproduce-ch9-lugre reproduce-fanuc \
	reproduce-ident docs-sync

all: test

setup: $(STAMP)
$(STAMP): requirements.txt constraints.txt
	@test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	@echo "installing the pinned dependencies into $(VENV) (a fresh machine downloads every wheel: minutes)"
	$(VPY) -m pip install --disable-pip-version-check --progress-bar on -r requirements.txt -c constraints.txt
	@touch $@

build: $(BUILT)
$(BUILT): $(STAMP) $(SRC)
	cd $(WS) && ../$(VENV)/bin/colcon --log-base log build --symlink-install --base-paths ../src \
		--event-handlers console_cohesion- 2>&1 | tail -n 3
	@# the offline replay's numba kernels into the user cache now, not on the first `replay offline` (issue 19)
	. $(WS)/install/setup.sh && $(VPY) -m flexjoint_estimation.precompile
	@touch $@

# lint and the suite both run; either failing fails the target (the suite's summary prints last)
test: build
	@rc=0; $(MAKE) --no-print-directory lint || rc=1; $(VPY) -m pytest -q || rc=1; exit $$rc

lint: build
	cd $(WS) && ../$(VENV)/bin/colcon --log-base log test --base-paths ../src --return-code-on-test-failure \
		--event-handlers console_cohesion- > log/colcon-test.txt 2>&1 || { cat log/colcon-test.txt; \
		../$(VENV)/bin/colcon test-result --verbose; exit 1; }
	cd $(WS) && ../$(VENV)/bin/colcon test-result

# Ubuntu 24.04 (Jazzy's Tier-1 platform) ships numpy 1.26.4 / scipy 1.11.4: a second venv with those
# (requirements-jazzy.txt), every other pin from constraints.txt, without the optional numba and
# filterpy. Tests that start node processes (marker graph) are left out: the installed executables
# run on $(VENV)'s interpreter, not this one; the workspace is built first (the launch and start-up
# tests read the install space). The Pinocchio wheels install --no-deps: cmeel-boost
# 1.90 declares numpy>=2 although its bindings run on 1.26 (the FANUC and URDF tests check it), as
# Jazzy's apt pinocchio does.
JVENV  := .venv-jazzy
JPY    := $(JVENV)/bin/python
JSTAMP := $(JVENV)/.installed
JSKIP  := numpy|scipy|numba|llvmlite|filterpy
JPIN   := pin|libpinocchio|eigenpy|coal|libcoal|cmeel|cmeel-[a-z0-9-]+
$(JSTAMP): requirements.txt constraints.txt requirements-jazzy.txt
	@test -x $(JPY) || $(PYTHON) -m venv $(JVENV)
	grep -v -E '^($(JSKIP)|$(JPIN))==' requirements.txt > $(JVENV)/requirements.txt
	grep -v -E '^($(JSKIP))==' constraints.txt | cat - requirements-jazzy.txt > $(JVENV)/constraints.txt
	$(JPY) -m pip install --disable-pip-version-check --progress-bar on -r $(JVENV)/requirements.txt \
		-r requirements-jazzy.txt -c $(JVENV)/constraints.txt
	$(JPY) -m pip install --disable-pip-version-check --no-deps $$(grep -E '^($(JPIN))==' constraints.txt)
	@touch $@

test-jazzy-deps: build $(JSTAMP)
	$(JPY) -c 'import numpy, scipy, pinocchio; print("jazzy deps: numpy", numpy.__version__, "scipy", scipy.__version__, "pinocchio", pinocchio.__version__)'
	$(JPY) -m pytest -q -p no:cacheprovider --ignore=test/graph -m 'not graph' $(JAZZY_ARGS)

# the graph tests under load: two busy loops on this 2-core machine (issue 10)
test-stress: build
	sh test/stress.sh $(VPY) -m pytest -q -m graph test/graph

demo: build
	. $(WS)/install/setup.sh && $(WS)/install/flexjoint_ilc/lib/flexjoint_ilc/campaign --name demo $(DEMO_ARGS)

bench: build
	. $(WS)/install/setup.sh && for b in bench/bench_*.py bench/profile_graph.py; do $(VPY) $$b || exit 1; done
	$(MAKE) docs-sync

# Figures from commands: each chapter's command writes docs/results/<name>.json/.md; docs-sync then
# regenerates the marked tables in README.md and docs/*.md (test/test_result_tables.py holds them equal).
# An idle 2-core machine: ch2 seconds, ch3 and ch5 (estimation) see their targets, ch6 ~10 min,
# ch8 ~10 min (twin campaigns on two workers + the demo on the graph), fanuc ~3 min.
RUN := . $(WS)/install/setup.sh && ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
LIB := $(WS)/install

reproduce: reproduce-ch2 reproduce-ch3 reproduce-ch4 reproduce-ch5 reproduce-ch6 reproduce-ch7 reproduce-ch8 \
	reproduce-ch8-load reproduce-ch9 reproduce-ch9-rounding reproduce-ch9-map reproduce-ch9-load-friction \
	reproduce-ch9-lugre \
	reproduce-fanuc reproduce-ident
	$(MAKE) docs-sync

reproduce-ch2: build
	$(RUN) $(VPY) -m flexjoint_sim.reproduce_models

reproduce-ch6: build
	$(RUN) nice -n 10 $(LIB)/flexjoint_control/lib/flexjoint_control/repro_ch6 --results --no-plots --out bags/reproduce/ch6

reproduce-ch8: build
	$(RUN) nice -n 10 $(LIB)/flexjoint_ilc/lib/flexjoint_ilc/reproduce_ch8

# issue 10: two `make demo` campaigns at once on the graph beside two CPU hogs, each against the twin
# to the bit -> docs/results/ch8_graph_load.{json,md} (~15 min on 2 cores)
reproduce-ch8-load: build
	$(RUN) $(VPY) -m flexjoint_ilc.load_check --iterations 10 --hogs 2 --concurrent 2
	$(RUN) $(VPY) -m flexjoint_sim.results sync

# seed ch. 9 (spec 06 §9, §12.2 RB-A/RB-B): arm ILC, 4 settings + RB-B + 1 extra, 3 seeds x 10 iterations
# of the 5 s square on the twin, two workers -> docs/results/ch9_arm.{json,md,/}
reproduce-ch9: build
	$(RUN) nice -n 10 $(LIB)/flexjoint_ilc/lib/flexjoint_ilc/reproduce_ch9 --workers 2 $(CH9_ARGS)
	$(MAKE) docs-sync

# the arm's rounding probes: each (9.12) setting at seed 0 with plan 0 x (1 + n eps), n = 0, ±1, ±3
# -> docs/results/ch9_rounding.{json,md} (~15 min on 2 cores); ch9_arm.json is not touched
reproduce-ch9-rounding: build
	$(RUN) nice -n 10 $(LIB)/flexjoint_ilc/lib/flexjoint_ilc/reproduce_ch9 --rounding-probes --workers 2 $(CH9R_ARGS)
	$(MAKE) docs-sync

# the ch. 9 experiment and its rounding probes on the simulated arm with the spec's passive load friction
# (spec 01 §3.4 option load_friction_velocity=load) -> docs/results/ch9_arm_load_friction and
# ch9_rounding_load_friction (~15 min on 2 cores); ch9_arm and ch9_rounding are not touched
reproduce-ch9-load-friction: build
	$(RUN) nice -n 10 $(LIB)/flexjoint_ilc/lib/flexjoint_ilc/reproduce_ch9 --workers 2 --load-friction-velocity load
	$(RUN) nice -n 10 $(LIB)/flexjoint_ilc/lib/flexjoint_ilc/reproduce_ch9 --rounding-probes --workers 2 \
		--load-friction-velocity load
	$(MAKE) docs-sync

# the ch. 9 experiment with the learning estimate's stage A reading friction as the nominal LuGre
# (--stage-a-friction lugre; the seed's (5.3) Coulomb term is the default) on both simulated arms
# -> docs/results/ch9_arm_lugre and ch9_arm_load_friction_lugre (~20 min on 2 cores)
reproduce-ch9-lugre: build
	$(RUN) nice -n 10 $(LIB)/flexjoint_ilc/lib/flexjoint_ilc/reproduce_ch9 --workers 2 --stage-a-friction lugre
	$(RUN) nice -n 10 $(LIB)/flexjoint_ilc/lib/flexjoint_ilc/reproduce_ch9 --workers 2 --stage-a-friction lugre \
		--load-friction-velocity load
	$(MAKE) docs-sync

# the arm ILC's iteration map measured on the twin (24 perturbed runs around plan 0, truth signal): its
# spectral radius per setting and its linearity, on the arm as configured, with the passive load friction and
# without friction, beside each load-side setting's truth-signal campaign on each
# -> docs/results/ch9_iteration_map.{json,md,/} (~10 min on 2 cores)
reproduce-ch9-map: build
	$(RUN) nice -n 10 $(LIB)/flexjoint_ilc/lib/flexjoint_ilc/reproduce_ch9 --iteration-map $(CH9M_ARGS)
	$(MAKE) docs-sync

reproduce-fanuc: build
	$(RUN) nice -n 10 $(VPY) -m flexjoint_control.reproduce_fanuc

# seed App. B (spec 01 §8, issue 20): identification on the simulator -> docs/results/ident{,_arm}.{json,md}
reproduce-ident: build
	$(RUN) nice -n 10 $(LIB)/flexjoint_ilc/lib/flexjoint_ilc/reproduce_ident
	$(RUN) nice -n 10 $(LIB)/flexjoint_ilc/lib/flexjoint_ilc/reproduce_ident --round-trip-probes
	$(RUN) nice -n 10 $(LIB)/flexjoint_ilc/lib/flexjoint_ilc/reproduce_ident --arm

docs-sync: build
	$(RUN) $(VPY) -m flexjoint_sim.results sync

reproduce-ch3: build
	. $(WS)/install/setup.sh && nice -n 10 $(WS)/install/flexjoint_control/lib/flexjoint_control/reproduce \
		--seeds 5 --out estimation_repro --result ch3_estimation --no-plots
	. $(WS)/install/setup.sh && $(VPY) -m flexjoint_sim.results sync

# seed ch. 4 (spec 03 §8): end-effector MD-KKF study, modes R and K, 5 seeds -> docs/results/estimation_ee.{json,md,/}
reproduce-ch4: build
	. $(WS)/install/setup.sh && nice -n 10 $(WS)/install/flexjoint_control/lib/flexjoint_control/reproduce_ee $(CH4_ARGS)
	. $(WS)/install/setup.sh && $(VPY) -m flexjoint_sim.results sync

# seed ch. 5 (spec 04 §13): 6-DOF arm load-side estimation study -> docs/results/estimation_arm.{json,md,/}
reproduce-ch5: build
	. $(WS)/install/setup.sh && nice -n 10 $(WS)/install/flexjoint_control/lib/flexjoint_control/reproduce_arm $(CH5_ARGS)
	. $(WS)/install/setup.sh && $(VPY) -m flexjoint_sim.results sync

# seed ch. 7 (spec 05 C.3): DOB / ARC on the arm -> docs/results/ch7.{json,md}
reproduce-ch7: build
	$(RUN) nice -n 10 $(LIB)/flexjoint_control/lib/flexjoint_control/repro_ch7 --jobs 2
	$(RUN) $(VPY) -m flexjoint_sim.results sync

clean:
	rm -rf $(WS)/build $(WS)/install $(WS)/log
