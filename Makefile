# motionlake: two commands on a fresh machine.
#   make run    set up, build, index sample_data/ into out/lake, print where the outputs are
#   make test   set up and run every test
#
# Setup needs only cargo and python3 (for the venv that the ecosystem tests read the lake with).
# CI sets CARGO_TARGET_DIR and MOTIONLAKE_SETUP_DIR outside the clone so rebuilds are incremental.

SHELL := /bin/bash
CARGO ?= cargo
SETUP_DIR ?= $(or $(MOTIONLAKE_SETUP_DIR),$(CURDIR)/.setup)
VENV := $(SETUP_DIR)/venv
TARGET_DIR := $(or $(CARGO_TARGET_DIR),$(CURDIR)/target)
BIN := $(TARGET_DIR)/release/motionlake
LAKE ?= out/lake
PY_PACKAGES := pyarrow==26.0.1 duckdb==2.0.1

.PHONY: run test setup build bench clean-lake

setup: $(VENV)/.ready

$(VENV)/.ready:
	@command -v $(CARGO) >/dev/null || { echo "cargo not found: install Rust (https://rustup.rs) first" >&2; exit 2; }
	python3 -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --disable-pip-version-check $(PY_PACKAGES)
	touch $@

build:
	$(CARGO) build --release --locked

run: setup build
	$(BIN) index sample_data --lake $(LAKE)
	$(BIN) render --lake $(LAKE) --sequence 16_27 --px-per-frame 2 -o out/16_27.png
	@echo
	@echo "The lake is in $(LAKE)/ (tables: sequences, skeletons, frames, motion_images, joint_maps);"
	@echo "out/16_27.png is the motion image of a CMU walk with a 90° turn. Try:"
	@echo "  $(VENV)/bin/python -c \"import duckdb; print(duckdb.sql(\\\"select format, count(*) takes, sum(frame_count) frames from '$(LAKE)/sequences/*.parquet' group by all\\\"))\""

test: setup
	MOTIONLAKE_PYTHON=$(VENV)/bin/python $(CARGO) test --release --locked

bench: build
	$(CARGO) bench --locked --bench ingest

clean-lake:
	rm -rf out
