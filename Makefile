PY ?= python3.11
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.stamp

.PHONY: setup bytecode test test-fast lint format demo demo-ardupilot bench chaos models evaluate \
	models-family models-family-imu evaluate-family clean

setup: $(STAMP)

# Re-installs only when pyproject.toml changes (or the venv is missing).
$(STAMP): pyproject.toml Makefile
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -e '.[sim,train,dev]'
	touch $@

# Bytecode for the editable sources, as an installed daemon has it (README): without it every start
# compiles the 1.8 MB generated dialect, which costs ~70 MB of peak RSS and ~0.4 s to READY
# (and an environment may set PYTHONDONTWRITEBYTECODE). Incremental: only changed files.
bytecode: setup
	$(BIN)/python -m compileall -q fdid firmware_sim

test: setup
	$(BIN)/python -m pytest -q

test-fast: setup
	$(BIN)/python -m pytest -q -m "not slow"

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: setup
	$(BIN)/ruff check --fix .
	$(BIN)/ruff format .

demo: bytecode
	$(BIN)/firmware-sim demo

# The same story with ArduPilot's own firmware as the vehicle (ArduCopter SITL from
# ../shared/tools/ardupilot-sitl): fdid on its SERIAL1, a ground station on SERIAL0; about a minute
demo-ardupilot: bytecode
	$(BIN)/python -m fdid.bench.sitl fly --motor $$(shuf -i 1-4 -n 1)

# The daemon's numbers end to end (docs/demo_bench.md): about 7 minutes; the table on stdout,
# everything in build/bench.json
bench: bytecode
	$(BIN)/python -m fdid.bench --out build/bench.json

# The chaos bench of issue 18 (docs/daemon.md, "Chaos bench"): each disturbance against a real
# fdid run with a fault flight, one row at a time, about 3 minutes; the table on stdout, everything
# in build/chaos.json. CHAOS_ARGS=--quick for a subset, CHAOS_ARGS="--soak 3600" for the soak.
chaos: bytecode
	$(BIN)/python -m fdid.bench.chaos --out build/chaos.json $(CHAOS_ARGS)

# The shipped bundles: models/ (IMU only) and models/outputs/ (IMU and motor outputs): the default
# campaigns (recorded with SERVO_OUTPUT_RAW), the default and the outputs recipes, export, the
# classifier gate (see models/README.md). Campaigns are resumable; each step can be re-run alone.
CAMPAIGNS := data/campaigns
models: setup
	$(BIN)/firmware-sim campaign --flights 680 --seed 1000 --duration 30 --out $(CAMPAIGNS)/train
	$(BIN)/firmware-sim campaign --flights 150 --seed 1001 --duration 120 --kinds none \
		--out $(CAMPAIGNS)/val-normal
	$(BIN)/firmware-sim campaign --flights 450 --seed 1004 --duration 120 --kinds none \
		--out $(CAMPAIGNS)/val-normal-b
	$(BIN)/firmware-sim campaign --flights 240 --seed 1006 --duration 30 --kinds partial \
		--out $(CAMPAIGNS)/train-partial
	$(BIN)/firmware-sim campaign --flights 680 --seed 1005 --duration 30 --out $(CAMPAIGNS)/train-b
	$(BIN)/firmware-sim campaign --flights 900 --seed 1009 --duration 120 --kinds none \
		--out $(CAMPAIGNS)/val-normal-trim
	$(BIN)/fdid train --data $(CAMPAIGNS)/train --val-data $(CAMPAIGNS)/val-normal \
		--threshold-data $(CAMPAIGNS)/val-normal-b --namer-data $(CAMPAIGNS)/train-partial \
		--namer-data $(CAMPAIGNS)/train-b --out data/checkpoints/default
	$(BIN)/fdid export --checkpoint data/checkpoints/default --out models
	$(BIN)/fdid gate --models models --data $(CAMPAIGNS)/train --data $(CAMPAIGNS)/train-partial \
		--data $(CAMPAIGNS)/val-normal
	$(BIN)/firmware-sim campaign --flights 300 --seed 1010 --duration 120 --kinds none \
		--missions aggressive,velocity --out $(CAMPAIGNS)/train-normal
	$(BIN)/fdid train --config docs/recipes/outputs.yaml --data $(CAMPAIGNS)/train \
		--val-data $(CAMPAIGNS)/val-normal --threshold-data $(CAMPAIGNS)/val-normal-b \
		--trim-threshold-data $(CAMPAIGNS)/val-normal-trim \
		--namer-data $(CAMPAIGNS)/train-partial --namer-data $(CAMPAIGNS)/train-b \
		--out data/checkpoints/outputs
	$(BIN)/fdid export --checkpoint data/checkpoints/outputs --out data/members/outputs
	# three more classifiers with the hard normal flight of train-normal as negatives, averaged
	# with the first (docs/learning_experiments.md §37); the thresholds chosen again on 48.4 h
	for s in 0 1 2; do \
		$(BIN)/fdid train --config docs/recipes/outputs-negatives-second.yaml --threads 1 --torch-seed $$s \
			--data $(CAMPAIGNS)/train --val-data $(CAMPAIGNS)/val-normal \
			--negatives-data $(CAMPAIGNS)/train-normal --out data/checkpoints/neg-m$$s && \
		$(BIN)/fdid export --checkpoint data/checkpoints/neg-m$$s --out data/members/neg-m$$s \
		|| exit 1; \
	done
	$(BIN)/fdid average --models data/members/outputs --member data/members/neg-m0 \
		--member data/members/neg-m1 --member data/members/neg-m2 --out data/members/average
	$(BIN)/fdid train --config docs/recipes/outputs.yaml --data $(CAMPAIGNS)/train \
		--val-data $(CAMPAIGNS)/val-normal --threshold-data $(CAMPAIGNS)/val-normal-b \
		--threshold-data $(CAMPAIGNS)/val-normal-trim --thresholds-only data/members/average \
		--out models/outputs
	$(BIN)/fdid gate --models models/outputs --data $(CAMPAIGNS)/train \
		--data $(CAMPAIGNS)/train-partial --data $(CAMPAIGNS)/val-normal
	# the torque trigger (docs/learning_experiments.md §39): the command model on the training
	# campaigns' normal flight, its threshold on the same 48.4 h of validation flight
	$(BIN)/fdid torque --models models/outputs --fit-data $(CAMPAIGNS)/train \
		--fit-data $(CAMPAIGNS)/train-normal --threshold-data $(CAMPAIGNS)/val-normal \
		--threshold-data $(CAMPAIGNS)/val-normal-b --threshold-data $(CAMPAIGNS)/val-normal-trim

# The model card's evaluation: test campaigns with their own seeds (faults; 10 h of normal flight)
evaluate: setup
	$(BIN)/firmware-sim campaign --flights 340 --seed 2000 --duration 30 --out $(CAMPAIGNS)/test
	$(BIN)/firmware-sim campaign --flights 240 --seed 3000 --duration 150 --kinds none \
		--out $(CAMPAIGNS)/test-normal
	$(BIN)/fdid eval --data $(CAMPAIGNS)/test --data $(CAMPAIGNS)/test-normal --models models \
		--report data/reports/default --baselines svm,minirocket --train-data $(CAMPAIGNS)/train

# models-family/ (issue "Any vehicle", models-family/README.md): the bundle for vehicles other
# than the F450. Its outputs path is trained on a family of 40 quads drawn for the seed
# (firmware-sim --vehicles family:40) with the commands less the hover learnt in flight and the
# hard normal flight of 300 more members as the classifier's negatives
# (docs/recipes/family-hover-negatives.yaml); its IMU-only path is the F450's (models/).
# Measured on 10 other family draws and the presets (docs/learning_experiments.md §30-31).
# About 50 min on 2 cores; writes data/models-family (copy it over models-family/ to ship it).
FAMILY := $(CAMPAIGNS)/fam
models-family: setup
	$(BIN)/firmware-sim campaign --flights 680 --seed 6000 --duration 30 --vehicles family:40 \
		--out $(FAMILY)-train
	$(BIN)/firmware-sim campaign --flights 150 --seed 6001 --duration 120 --kinds none \
		--vehicles family:40 --out $(FAMILY)-val-normal
	$(BIN)/firmware-sim campaign --flights 300 --seed 6002 --duration 120 --kinds none \
		--missions aggressive,velocity --vehicles family --out $(FAMILY)-train-normal
	$(BIN)/fdid train --config docs/recipes/family-hover-negatives.yaml --data $(FAMILY)-train \
		--val-data $(FAMILY)-val-normal --negatives-data $(FAMILY)-train-normal \
		--out data/checkpoints/family-hover-neg
	mkdir -p data/models-family
	cp models/manifest.json models/*.onnx data/models-family/
	$(BIN)/fdid export --checkpoint data/checkpoints/family-hover-neg \
		--out data/models-family/outputs
	$(BIN)/fdid gate --models data/models-family/outputs --data $(FAMILY)-train \
		--data $(FAMILY)-val-normal

# The IMU-only path trained on the same family with its hard normal flight as negatives
# (docs/recipes/family-imu-negatives.yaml, docs/learning_experiments.md §34; §18 had the default
# recipe): fewer false alarms on unseen family members than the F450's IMU path, but worse on
# ArduCopter SITL once calibrated, so models-family/ keeps the F450's. Needs models-family's
# campaigns; writes data/models-family-imu (IMU only).
models-family-imu: setup
	$(BIN)/fdid train --config docs/recipes/family-imu-negatives.yaml --data $(FAMILY)-train \
		--val-data $(FAMILY)-val-normal --negatives-data $(FAMILY)-train-normal \
		--out data/checkpoints/family-imu-neg
	$(BIN)/fdid export --checkpoint data/checkpoints/family-imu-neg --out data/models-family-imu
	$(BIN)/fdid gate --models data/models-family-imu --data $(FAMILY)-train \
		--data $(FAMILY)-val-normal

# models-family/ on vehicles no training flight came from: 10 more family draws and the three
# presets (faults; normal flight; each preset's 19 min of calibration flights for fdid calibrate)
PRESETS := data/presets
FAMILY_MODELS ?= models-family
evaluate-family: setup
	$(BIN)/firmware-sim campaign --flights 60 --seed 7000 --duration 30 --vehicles family:10 \
		--out $(FAMILY)-test
	$(BIN)/firmware-sim campaign --flights 30 --seed 7001 --duration 120 --kinds none \
		--vehicles family:10 --out $(FAMILY)-test-normal
	$(BIN)/fdid eval --data $(FAMILY)-test --data $(FAMILY)-test-normal --models $(FAMILY_MODELS) \
		--report data/reports/family
	for v in camera14 racer250 heavy18; do \
		$(BIN)/firmware-sim campaign --flights 60 --seed 5300 --duration 30 --vehicles $$v \
			--out $(PRESETS)/$$v-test && \
		$(BIN)/firmware-sim campaign --flights 30 --seed 5200 --duration 120 --kinds none \
			--vehicles $$v --out $(PRESETS)/$$v-normal && \
		$(BIN)/firmware-sim campaign --flights 10 --seed 5100 --duration 120 --kinds none \
			--vehicles $$v --out $(PRESETS)/$$v-cal && \
		$(BIN)/fdid eval --data $(PRESETS)/$$v-test --data $(PRESETS)/$$v-normal \
			--models $(FAMILY_MODELS) --report data/reports/family-$$v || exit 1; \
	done

clean:
	rm -rf build dist *.egg-info .pytest_cache .ruff_cache
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +
