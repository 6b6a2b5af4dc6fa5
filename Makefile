# costmap-data: the commands a new user runs. Everything installs into .venv from this repository's own files.
PYTHON ?= python3
VENV ?= .venv
TORCH_SPEC ?= torch==2.13.0
BIN := $(VENV)/bin
DEMO_OUT ?= demo-out
REPRO_OUT ?= reproduce-out
CLI := $(BIN)/costmap-data
# The synthetic world of the demo and of `make reproduce`: runs x seconds of a 40 Hz camera at the network's
# 640x512 input size (the Flea3 calibration scaled), alternating directions, target speeds drawn in 3-8 m/s.
DEMO_RUNS ?= 4
DEMO_SECONDS ?= 30
REPRO_RUNS ?= 6
REPRO_SECONDS ?= 40
SYNTH_ARGS ?= --camera-hz 40 --image-size 640x512 --format ros1 --seed 0 --workers 2
DRIVE_ARGS ?= --rollouts 1920 --horizon 75
TRAIN_ARGS ?=

.PHONY: install test lint demo reproduce table1 table1-quick generalize clean

$(BIN)/costmap-data: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet "$(TORCH_SPEC)"
	$(BIN)/pip install --quiet -e ".[dev]"
	touch $@

install: $(BIN)/costmap-data

test: install
	$(BIN)/python -m pytest -q

lint: install
	$(BIN)/ruff check costmap_data tests scripts
	$(BIN)/mypy

# The main job end to end on the built-in synthetic world: logs -> shards -> top-down network -> scores -> laps.
demo: install
	$(CLI) synth --out $(DEMO_OUT)/world --runs $(DEMO_RUNS) --duration $(DEMO_SECONDS) $(SYNTH_ARGS)
	$(CLI) extract $(DEMO_OUT)/world/bags --out $(DEMO_OUT)/data
	$(CLI) sync $(DEMO_OUT)/data --survey $(DEMO_OUT)/world/survey/track.geojson \
		--extrinsics $(DEMO_OUT)/world/rig/extrinsics.yaml
	$(CLI) label $(DEMO_OUT)/data --homography --survey $(DEMO_OUT)/world/survey/track.geojson \
		--camera $(DEMO_OUT)/world/rig/camera.yaml --extrinsics $(DEMO_OUT)/world/rig/extrinsics.yaml
	$(CLI) show $(DEMO_OUT)/data --out $(DEMO_OUT)/sheets --frames 2
	$(CLI) train $(DEMO_OUT)/data --target topdown --preset demo --out $(DEMO_OUT)/runs/topdown $(TRAIN_ARGS)
	$(CLI) evaluate $(DEMO_OUT)/runs/topdown --data $(DEMO_OUT)/data
	$(CLI) drive $(DEMO_OUT)/runs/topdown --costmap model --speed 5 --laps 2 $(DRIVE_ARGS) \
		--out $(DEMO_OUT)/drive/topdown
	@echo "demo: sheets in $(DEMO_OUT)/sheets, report $(DEMO_OUT)/runs/topdown/eval/report.md, laps in $(DEMO_OUT)/drive"

# The paper's comparison: both networks on the same data, scored, compared (does top-down beat image-plane?).
reproduce: install
	$(CLI) synth --out $(REPRO_OUT)/world --runs $(REPRO_RUNS) --duration $(REPRO_SECONDS) $(SYNTH_ARGS)
	$(CLI) extract $(REPRO_OUT)/world/bags --out $(REPRO_OUT)/data
	$(CLI) sync $(REPRO_OUT)/data --survey $(REPRO_OUT)/world/survey/track.geojson \
		--extrinsics $(REPRO_OUT)/world/rig/extrinsics.yaml
	$(CLI) label $(REPRO_OUT)/data --homography --survey $(REPRO_OUT)/world/survey/track.geojson \
		--camera $(REPRO_OUT)/world/rig/camera.yaml --extrinsics $(REPRO_OUT)/world/rig/extrinsics.yaml
	$(MAKE) --no-print-directory -j2 $(addprefix reproduce-train-,$(REPRO_NETS))
	for r in $(REPRO_NETS); do $(CLI) evaluate $(REPRO_OUT)/runs/$$r --data $(REPRO_OUT)/data || exit 1; done
	$(CLI) compare $(addprefix $(REPRO_OUT)/runs/,$(REPRO_NETS)) --out $(REPRO_OUT)/compare.md

# The two networks train side by side, one torch thread each (a train run uses cores minus its loader workers).
# SEEDS=N > 1 adds runs/<target>-seed1 .. -seed<N-1> (training seed k); compare then reports mean ± sd across seeds.
SEEDS ?= 1
REPRO_NETS := topdown imageplane $(foreach s,$(shell seq 1 $$(( $(SEEDS) - 1 ))),topdown-seed$(s) imageplane-seed$(s))
reproduce-train-%: install
	@mkdir -p $(REPRO_OUT)/seeds && printf 'seed: %s\n' $(or $(word 2,$(subst -seed, ,$*)),0) > $(REPRO_OUT)/seeds/$*.yaml
	$(CLI) train $(REPRO_OUT)/data --target $(firstword $(subst -seed, ,$*)) --preset demo --out $(REPRO_OUT)/runs/$* \
		--config $(REPRO_OUT)/seeds/$*.yaml $(TRAIN_ARGS)

# The paper's Table 1 protocol on the reproduce networks: ground truth, top-down and image-plane networks and the
# two oracles (the truth label in each representation), both directions, TABLE_SEEDS seeds (world noise and
# controller), TABLE_LAPS laps per setting; two settings drive at once (make -j2), one torch thread each.
TABLE_SPEEDS ?= 5,6,7,8
TABLE_LAPS ?= 10
TABLE_SEEDS ?= 0,1,2
TABLE_OUT ?= $(REPRO_OUT)/table1
TABLE_RUNS ?= $(REPRO_OUT)/runs
TABLE_DRIVE = --sweep $(TABLE_SPEEDS) --directions ccw,cw --laps $(TABLE_LAPS) --seeds $(TABLE_SEEDS) $(DRIVE_ARGS) -q
TABLE_MAPS = truth topdown imageplane oracle-topdown oracle-imageplane
table1: install
	$(MAKE) --no-print-directory -j2 $(addprefix table1-map-,$(TABLE_MAPS))
	$(CLI) table1 $(TABLE_OUT) --out $(TABLE_OUT)/table1.md

# The same on 1 seed, 6 and 8 m/s, 3 laps (8.7 min measured on 2 free cores; BENCHMARKS.md, drive).
table1-quick: install
	$(MAKE) --no-print-directory table1 TABLE_SPEEDS=6,8 TABLE_LAPS=3 TABLE_SEEDS=0 TABLE_OUT=$(REPRO_OUT)/table1-quick

table1-map-truth table1-map-oracle-topdown table1-map-oracle-imageplane: table1-map-%: install
	OMP_NUM_THREADS=1 $(CLI) drive --costmap $* $(TABLE_DRIVE) --out $(TABLE_OUT)/$*

table1-map-topdown table1-map-imageplane: table1-map-%: install
	OMP_NUM_THREADS=1 $(CLI) drive $(TABLE_RUNS)/$* --costmap model $(TABLE_DRIVE) --out $(TABLE_OUT)/$*

# Generalisation: both networks trained on randomised worlds (a procedural track, scenery and harder camera per run),
# scored and driven on surveys no training world used (AutoRally's Marietta and Gazebo, plus GENERALIZE_SURVEY).
# Sized for 2 cores (see BENCHMARKS.md "generalize"): 256 worlds x 4 s at 10 Hz = 10,240 training frames (many short
# worlds: what generalises is the number of tracks and appearances, not frames of one; 64 worlds x 15 s, about as
# many frames, scored lower on both held-out surveys). The networks' settings are
# scripts/generalize/train-<target>.yaml (top-down: the ground-warp variant; both: mirror augmentation).
GENERALIZE_OUT ?= generalize-out
GENERALIZE_RUNS ?= 256
GENERALIZE_SECONDS ?= 4
GENERALIZE_HZ ?= 10
GENERALIZE_HELDOUT_RUNS ?= 4
GENERALIZE_HELDOUT_SECONDS ?= 30
REAL ?= ../shared/real
GENERALIZE_SURVEYS ?= $(REAL)/autorally/marietta/track_boundaries.npz $(REAL)/autorally/gazebo/track_boundaries.npz
GENERALIZE_SURVEY ?=
GENERALIZE_LAPS ?= 10
GENERALIZE_SPEED ?= 6
GENERALIZE_TRAIN_ARGS ?= $(TRAIN_ARGS)
generalize: install
	$(CLI) synth --out $(GENERALIZE_OUT)/world --config scripts/generalize/train-world.yaml --runs $(GENERALIZE_RUNS) \
		--duration $(GENERALIZE_SECONDS) --camera-hz $(GENERALIZE_HZ) --image-size 640x512 --format ros1 --seed 0 \
		--workers 2
	$(CLI) extract $(GENERALIZE_OUT)/world/bags --out $(GENERALIZE_OUT)/data
	$(CLI) sync $(GENERALIZE_OUT)/data --survey $(GENERALIZE_OUT)/world/survey \
		--extrinsics $(GENERALIZE_OUT)/world/rig/extrinsics.yaml
	$(CLI) label $(GENERALIZE_OUT)/data --homography --survey $(GENERALIZE_OUT)/world/survey \
		--camera $(GENERALIZE_OUT)/world/rig/camera.yaml --extrinsics $(GENERALIZE_OUT)/world/rig/extrinsics.yaml \
		--truth $(GENERALIZE_OUT)/world/truth
	$(MAKE) --no-print-directory -j2 generalize-train-topdown generalize-train-imageplane
	$(CLI) evaluate $(GENERALIZE_OUT)/runs/topdown --data $(GENERALIZE_OUT)/data \
		--config scripts/generalize/evaluate.yaml
	$(CLI) evaluate $(GENERALIZE_OUT)/runs/imageplane --data $(GENERALIZE_OUT)/data \
		--config scripts/generalize/evaluate.yaml
	DRIVE_ARGS="$(DRIVE_ARGS)" $(BIN)/python scripts/generalize.py heldout --out $(GENERALIZE_OUT) \
		$(foreach s,$(GENERALIZE_SURVEYS) $(GENERALIZE_SURVEY),--survey $(s)) --runs $(GENERALIZE_HELDOUT_RUNS) \
		--seconds $(GENERALIZE_HELDOUT_SECONDS) --hz $(GENERALIZE_HZ) --laps $(GENERALIZE_LAPS) \
		--speed $(GENERALIZE_SPEED)
	$(BIN)/python scripts/generalize.py report --out $(GENERALIZE_OUT)

generalize-train-%: install
	$(CLI) train $(GENERALIZE_OUT)/data --target $* --preset demo --out $(GENERALIZE_OUT)/runs/$* \
		--config scripts/generalize/train-$*.yaml $(GENERALIZE_TRAIN_ARGS)

clean:
	rm -rf $(VENV) $(DEMO_OUT) $(REPRO_OUT) $(GENERALIZE_OUT) .pytest_cache .mypy_cache .ruff_cache
