# VANSPR: two commands do everything on a fresh machine.
#   make demo   install what is missing, build, run the main job on the embedded default
#   make test   the same set-up, then every test
# One optimized build (--release) is shared by tests, demo and bench.

CARGO  ?= cargo
# Debian's split OpenCV packages ship no pkg-config file: tell the opencv crate where they are.
MULTIARCH := $(shell dpkg-architecture -qDEB_HOST_MULTIARCH 2>/dev/null || echo x86_64-linux-gnu)
export OPENCV_LINK_LIBS := opencv_core,opencv_imgproc,opencv_calib3d,opencv_features2d,opencv_flann
export OPENCV_LINK_PATHS := /usr/lib/$(MULTIARCH)
export OPENCV_INCLUDE_PATHS := /usr/include/opencv4,/usr/include/$(MULTIARCH)/opencv4
# Mesa's Vulkan loader warns on every start when no session runtime directory is set.
export XDG_RUNTIME_DIR ?= /tmp
BUILD  := --release
VANSPR := target/release/vanspr
DEMO   := build/demo

.PHONY: setup build test demo bench clean

setup:
	@bash scripts/setup.sh

build: setup
	$(CARGO) build $(BUILD) --workspace --bins

test: build
	$(CARGO) test $(BUILD) --workspace

# Until the vision loop exists, the deepest end-to-end path: simulate an approach run with
# landmark observations, validate it, and fly it with the tight update (free inertial alongside).
demo: build
	$(VANSPR) sim scenarios/demo-approach.toml --out $(DEMO)/run
	$(VANSPR) check-log $(DEMO)/run
	$(VANSPR) fly --log $(DEMO)/run --mode aided --update landmarks --out $(DEMO)/tight

clean:
	$(CARGO) clean
	rm -rf build

bench: build
	$(CARGO) run $(BUILD) -q -p vanspr-bench
