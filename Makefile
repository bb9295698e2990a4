# Standalone workflow on a machine without apt ROS (see README).  Every
# target first runs tools/bootstrap.sh, which installs what is missing and
# rebuilds the package with colcon, so each command works on a fresh clone.
SHELL := /bin/bash
ENV := set +u; source .venv/bin/activate; source _ws/install/setup.bash; set -u;
PYTEST_ARGS ?=
DEMO_ARGS ?=

.PHONY: setup demo demo-processes test bench bench-cost bench-realtime bench-twohosts \
	evidence flex tune tune-realtime lock clean

setup:
	bash tools/bootstrap.sh

# The main job: the paper's experiment through the ROS nodes (lockstep).
demo: setup
	$(ENV) tools/ros2run ff_snap_ros demo --out out/demo $(DEMO_ARGS)

demo-processes: setup
	$(ENV) tools/ros2run ff_snap_ros demo --processes --out out/demo-processes $(DEMO_ARGS)

# The whole test suite: unit, numerics, ROS nodes over DDS, linters.
test: setup
	$(ENV) python -m pytest $(PYTEST_ARGS)

# Learn theta by ILC over the ROS loop (bd and mr); TUNE_ARGS for options.
TUNE_ARGS ?=
tune: setup
	$(ENV) tools/ros2run ff_snap_ros tuner --out out/tuner $(TUNE_ARGS)

# Learn theta by ILC trials on a live real-time loop, as on a machine: goals,
# no reset (docs/tuning.md); the real-time plant simulator stands in for the
# robot unless TUNE_ARGS has --attach.  TUNE_ARGS for options.
tune-realtime: setup
	$(ENV) tools/ros2run ff_snap_ros tuner --realtime --out out/tuner-realtime $(TUNE_ARGS)

# The speed benchmarks (docs/benchmarks.md), each recorded in its
# bench/results/<benchmark>.json with machine, date, commit and command.
bench: setup
	$(ENV) python bench/bench_feedforward.py --json
	$(ENV) python bench/bench_trajectory.py --json
	$(ENV) python bench/bench_plant.py --json
	$(ENV) python bench/bench_realtime_plant.py --json
	$(ENV) python bench/bench_recorder.py --json
	$(ENV) python bench/bench_loop.py --json

# The lockstep loop's cost curve (joints 1-16, 1-100 s of motion; minutes).
bench-cost: setup
	$(ENV) python bench/bench_cost_curve.py --json --png docs/cost_curve.png

# The whole loop in real time, as processes (10 minutes per configuration
# with BENCH_RT_ARGS="--seconds 600"; add --json to record it in
# bench/results/realtime-<configuration>.json); see docs/realtime.md.
BENCH_RT_ARGS ?=
bench-realtime: setup
	$(ENV) python bench/bench_realtime.py $(BENCH_RT_ARGS)

# The loop with the plant across a lossy veth link between two network
# namespaces (root; about 10 minutes, most of it Fast DDS's default timing
# at 20 % loss: BENCH_2H_ARGS=--no-default skips that); docs/reliability.md.
BENCH_2H_ARGS ?=
bench-twohosts: setup
	$(ENV) python bench/bench_twohosts.py $(BENCH_2H_ARGS)

# The tables of docs/evidence.md, offline, about three minutes: printed as
# markdown and recorded with machine, date, commit and command in
# bench/results/{baselines,modes,flex,coupled}.json.
evidence: setup
	$(ENV) python bench/bench_baselines.py --json
	$(ENV) python bench/bench_modes.py --json
	$(ENV) python bench/bench_flex.py --json
	$(ENV) python bench/bench_coupled.py --json

# Task flexibility through the ROS loop (docs/evidence.md section 5): theta
# learned by ILC over ROS on the paper's move, run unchanged on 9 unseen
# moves (bd, mr, sampled half; PTC), about 3 minutes; tables printed,
# out/flex/flex_<method>.png, every number in bench/results/flex-ros.json.
FLEX_ARGS ?=
flex: setup
	$(ENV) python bench/bench_flex_ros.py --json --out out/flex $(FLEX_ARGS)

# Regenerate requirements/jazzy.lock from requirements/jazzy.in.
lock:
	python3 tools/make_lock.py

clean:
	rm -rf _ws out
