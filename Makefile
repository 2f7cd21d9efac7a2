# The two commands of the README:
#   make train   set everything up and run the main job on the built-in defaults
#   make test    set everything up and run every test (what .ci/run runs)
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
CARGO ?= cargo

.PHONY: train test venv build lint rust-test py-test stubs bench clean study

# The pinned requirements, then py_client itself as an editable package (pyproject.toml; its
# dependencies are the pins above, hence --no-deps; setuptools, pinned in
# requirements-client.txt, builds it without a download).
$(VENV)/.installed: requirements.txt requirements-client.txt pyproject.toml
	python3 -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --disable-pip-version-check -r requirements.txt
	$(VENV)/bin/pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	touch $@

venv: $(VENV)/.installed

build:
	$(CARGO) build --release --workspace --all-targets

lint: venv
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --release --workspace --all-targets -- -D warnings
	RUSTDOCFLAGS="-D warnings" $(CARGO) doc --no-deps --workspace --quiet
	$(VENV)/bin/ruff check py_client tests bench
	$(VENV)/bin/ruff format --check py_client tests bench

rust-test:
	$(CARGO) test --release --workspace

# The gRPC stubs (py_client/_gen/, gitignored) are made here and only here: py_client.client
# raises an error naming this target where they are missing or older than the .proto.
stubs: venv
	$(PY) py_client/gen_proto.py

# pytest exits 5 when it collected no test: that is a failure here, as every other non-zero code.
py-test: venv build stubs
	$(PY) -m pytest -q tests

test: lint build rust-test py-test

# The main job: train the hierarchical-discriminator algorithm on the default (generated) walk
# for a short budget, then plot pose error against iteration and render the policy beside the
# reference (runs/main/pose_error.png, runs/main/eval/rollout.gif, runs/main/eval/rollout.glb).
# Each `make train` starts a fresh run in $(RUN) (a previous one there is replaced).
RUN ?= runs/main
ITERATIONS ?= 150
BUDGET_S ?= 480
train: venv build stubs
	rm -rf $(RUN)
	$(PY) py_client/train.py --algo hier --iterations $(ITERATIONS) --time-budget $(BUDGET_S) --run-dir $(RUN)
	$(PY) py_client/plot.py $(RUN) --source eval --out $(RUN)/pose_error.png
	$(PY) py_client/evaluate.py $(RUN) --out $(RUN)/eval

# Benchmarks (docs/benchmarks.md): not part of the tests.
bench: venv build stubs
	$(VENV)/bin/pip install --quiet --disable-pip-version-check -r requirements-bench.txt
	$(CARGO) bench -p sim --bench dynamics
	$(PY) bench/dynamics_peers.py
	$(PY) bench/step_peers.py --envs 32 --repeats 9
	$(PY) bench/step_peers.py --envs 128 --repeats 9
	$(PY) bench/physics_accuracy.py
	$(PY) bench/server_throughput.py
	$(PY) bench/multi_server.py
	$(PY) bench/train_throughput.py

clean:
	rm -rf target $(VENV)

# The study (docs/study.md): the grid of configs/study.yaml as Ray Tune trials, resumable
# (run it again to continue); results in runs/study/amp_study/. Not part of the tests.
# STUDY_ARGS passes options, e.g. `make study STUDY_ARGS="--stop-by 18:00"` to start no trial
# that would not finish by 18:00.
STUDY_ARGS ?=
study: venv build stubs
	$(PY) py_client/study.py $(STUDY_ARGS)
