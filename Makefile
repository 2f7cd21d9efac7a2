# The two commands of the README:
#   make train   set everything up and run the main job on the built-in defaults
#   make test    set everything up and run every test (what .ci/run runs)
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
CARGO ?= cargo

.PHONY: train test venv build lint rust-test py-test bench clean

$(VENV)/.installed: requirements.txt
	python3 -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --disable-pip-version-check -r requirements.txt
	touch $@

venv: $(VENV)/.installed

build:
	$(CARGO) build --release --workspace --all-targets

lint: venv
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --release --workspace --all-targets -- -D warnings
	$(VENV)/bin/ruff check py_client tests bench
	$(VENV)/bin/ruff format --check py_client tests bench

rust-test:
	$(CARGO) test --release --workspace

# pytest exits 5 when it collected no test: that is a failure here, as every other non-zero code.
py-test: venv build
	$(PY) -m pytest -q tests

test: lint build rust-test py-test

train: venv build
	$(CARGO) run --release -p sim --bin sim-demo

bench: venv build
	$(CARGO) bench -p sim --bench dynamics
	$(PY) bench/dynamics_peers.py

clean:
	rm -rf target $(VENV)
