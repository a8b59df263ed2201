# VANSPR: two commands do everything on a fresh machine.
#   make demo   install what is missing, build, run the main job on the embedded default
#   make test   the same set-up, then every test
# One optimized build (--release) is shared by tests, demo and bench.

CARGO  ?= cargo
BUILD  := --release
VANSPR := target/release/vanspr
DEMO   := build/demo

.PHONY: setup build test demo clean

setup:
	@bash scripts/setup.sh

build: setup
	$(CARGO) build $(BUILD) --workspace --bins

test: build
	$(CARGO) test $(BUILD) --workspace

demo: build
	$(VANSPR) check-log tests/fixtures/stationary-2s

clean:
	$(CARGO) clean
	rm -rf build
