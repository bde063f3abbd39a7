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
# The lake of pipelines/sample.toml, which `make run` runs.
LAKE := out/lake
PY_PACKAGES := pyarrow==26.0.1 duckdb==2.0.1
# ONNX Runtime for inference (its wheel ships the shared library that `ort` loads at run time) and
# onnx for the exporter's checker test. ort 2.0.0-rc.15 with api-31 needs ONNX Runtime >= 1.31.
ORT_VERSION := 1.31.1
ONNX_PACKAGES := onnxruntime==$(ORT_VERSION) onnx==1.23.2
ORT_STAMP := $(VENV)/.onnxruntime-$(ORT_VERSION)
# scipy for the graph export's test: Morphable Graphs evaluates its splines with scipy's splev.
SCIPY_PACKAGES := scipy==1.17.1
SCIPY_STAMP := $(VENV)/.scipy-1.17.1
# Pillow for the motion image test that compares our bicubic resize with PIL's.
PILLOW_PACKAGES := pillow==12.1.1
PILLOW_STAMP := $(VENV)/.pillow-12.1.1
# The Delta Lake readers and the S3 server for tests/delta_lake.rs, in a venv of their own: DuckDB's
# delta extension ships on PyPI for duckdb 1.5.5 only, while the main venv has duckdb 2. moto's
# standalone server is the S3 endpoint the tests start on 127.0.0.1 (it honours If-None-Match).
DELTA_VENV := $(SETUP_DIR)/delta-venv
DELTA_PACKAGES := deltalake==1.7.0 polars==2.2.0 pyarrow==26.0.1 duckdb==1.5.5 duckdb-extension-delta==1.5.5 duckdb-extension-httpfs==1.5.5 'moto[server]==5.2.7'
DELTA_STAMP := $(DELTA_VENV)/.deltalake-1.7.0-duckdb-1.5.5-moto-5.2.7
# three.js and the Khronos glTF validator for the clips test: GLB clips are checked by the
# validator, loaded by three's own GLTFLoader and played by its AnimationMixer in node
# (tests/js/sample_glb.mjs). Needs node and npm.
NODE_PACKAGES := three@0.187.0 gltf-validator@2.0.0-dev.3.10
NODE_MODULES := $(SETUP_DIR)/node/node_modules
NODE_STAMP := $(SETUP_DIR)/node/.three-0.187.0-gltf-validator-2.0.0-dev.3.10
# Found by the shell when a recipe line runs, i.e. after setup installed the wheel (make's own
# wildcard would be expanded before that). A caller's ORT_DYLIB_PATH wins.
ORT_LIB = $$(ls $(VENV)/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so.$(ORT_VERSION) 2>/dev/null | head -n 1)
ORT_ENV = ORT_DYLIB_PATH="$${ORT_DYLIB_PATH:-$(ORT_LIB)}"

.PHONY: run test setup browser build bench clean-lake

setup: $(VENV)/.ready $(ORT_STAMP) $(SCIPY_STAMP) $(PILLOW_STAMP)

# Debian's Chromium, for the test that opens the run report in a headless browser.
browser:
	@command -v chromium >/dev/null || { \
	  echo "installing Debian's chromium (for tests/report_html.rs)"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq chromium >/dev/null; }

$(VENV)/.ready:
	@command -v $(CARGO) >/dev/null || { echo "cargo not found: install Rust (https://rustup.rs) first" >&2; exit 2; }
	python3 -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --disable-pip-version-check $(PY_PACKAGES)
	touch $@

# A separate stamp so that an existing venv gains ONNX Runtime without being rebuilt.
$(ORT_STAMP): $(VENV)/.ready
	$(VENV)/bin/pip install --quiet --disable-pip-version-check $(ONNX_PACKAGES)
	@test -n "$(ORT_LIB)" || { echo "onnxruntime $(ORT_VERSION) installed but libonnxruntime.so.$(ORT_VERSION) is not in $(VENV)" >&2; exit 2; }
	touch $@

$(DELTA_STAMP):
	python3 -m venv $(DELTA_VENV)
	$(DELTA_VENV)/bin/pip install --quiet --disable-pip-version-check $(DELTA_PACKAGES)
	touch $@

$(SCIPY_STAMP): $(VENV)/.ready
	$(VENV)/bin/pip install --quiet --disable-pip-version-check $(SCIPY_PACKAGES)
	touch $@

$(PILLOW_STAMP): $(VENV)/.ready
	$(VENV)/bin/pip install --quiet --disable-pip-version-check $(PILLOW_PACKAGES)
	touch $@

$(NODE_STAMP):
	@command -v npm >/dev/null || { \
	  echo "installing Debian's nodejs and npm (tests/clips.rs loads GLB clips with three.js)"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq nodejs npm >/dev/null; }
	npm install --prefix $(SETUP_DIR)/node --no-audit --no-fund --save-exact $(NODE_PACKAGES)
	touch $@

build:
	$(CARGO) build --release --locked

SAMPLE_MODEL := sample_data/models/dtfcn-sample.onnx

run: setup build
	$(ORT_ENV) $(BIN) run pipelines/sample.toml
	$(BIN) render --lake $(LAKE) --sequence 16_27 --px-per-frame 2 --labels auto:contact-v2 --labels 'segments:*' -o out/16_27.png
	$(BIN) eval --lake $(LAKE) --reference auto:contact-v2 --candidate-table segments --candidate '*' --confusion out/confusion.png | head -n 8
	$(BIN) view --lake $(LAKE) --sequence 16_27 --sequence 131_03 --sequence walk_and_turn_left --sequence 'RobotExpressive.glb Walking' -o out/view.html
	@echo
	@echo "The lake is in $(LAKE)/: sequences, skeletons, frames, motion_images, joint_maps, labels,"
	@echo "segments and frame_predictions (the sample DT-FCN's output, $(SAMPLE_MODEL))."
	@echo "out/view.html: a player for four of the takes (open it in a browser): stick figures, motion images,"
	@echo "the auto-labels' and the model's strips; correct segments there and download them as a labels CSV."
	@echo "out/16_27.png: a CMU walk with a 90° turn, its auto-labels and the model's segments under it;"
	@echo "out/confusion.png: the model against the auto-labels (these are its own training takes; held out"
	@echo "by take it scores 68 % frame accuracy, see docs/model.md)."
	@echo "out/graph/: the motion graph of the model's segments (graph.svg, graph.json, segments.csv), the"
	@echo "cut clips (mg/) and a DFKI Morphable Graphs package (motion_graph.zip); tables graph_nodes,"
	@echo "graph_edges and graph_clips are in the lake. $(LAKE)/report.html is the run's report (open it in a browser)."
	@echo "Ask the lake in SQL:"
	@echo "  $(BIN) query --lake $(LAKE) \"SELECT primitive, count(*) AS segments FROM segments GROUP BY primitive ORDER BY segments DESC\""
	@echo "or with DuckDB:"
	@echo "  $(VENV)/bin/python -c \"import duckdb; print(duckdb.sql(\\\"select primitive, count(*) segments, round(avg(confidence), 2) confidence from '$(LAKE)/segments/*.parquet' group by all order by 2 desc\\\"))\""

test: setup browser $(NODE_STAMP) $(DELTA_STAMP)
	MOTIONLAKE_PYTHON=$(VENV)/bin/python MOTIONLAKE_DELTA_PYTHON=$(DELTA_VENV)/bin/python MOTIONLAKE_SETUP_DIR=$(SETUP_DIR) MOTIONLAKE_NODE_MODULES=$(NODE_MODULES) MOTIONLAKE_REQUIRE_ORT=1 MOTIONLAKE_REQUIRE_CHROMIUM=1 MOTIONLAKE_REQUIRE_ALL=1 $(ORT_ENV) $(CARGO) test --release --locked --workspace --no-fail-fast

bench: setup build
	$(CARGO) bench --locked --bench ingest
	MOTIONLAKE_PYTHON=$(VENV)/bin/python $(ORT_ENV) $(CARGO) bench --locked --bench model

clean-lake:
	rm -rf out
