# VANSPR: two commands do everything on a fresh machine.
#   make demo   install what is missing, build, run the main job on the embedded default
#   make test   the same set-up, then every test
# One optimized build (--release) is shared by tests, demo and bench.

CARGO  ?= cargo
# Debian's split OpenCV packages ship no pkg-config file: tell the opencv crate where they are.
MULTIARCH := $(shell dpkg-architecture -qDEB_HOST_MULTIARCH 2>/dev/null || echo x86_64-linux-gnu)
export OPENCV_LINK_LIBS := opencv_core,opencv_imgproc,opencv_calib3d,opencv_features2d,opencv_flann,opencv_video,opencv_dnn,opencv_videoio
export OPENCV_LINK_PATHS := /usr/lib/$(MULTIARCH)
export OPENCV_INCLUDE_PATHS := /usr/include/opencv4,/usr/include/$(MULTIARCH)/opencv4
# Mesa's Vulkan loader warns on every start when no session runtime directory is set.
export XDG_RUNTIME_DIR ?= /tmp
BUILD  := --release
VANSPR := target/release/vanspr
DEMO   := build/demo

.PHONY: setup build test test-cluster demo bench bench-quick bench-cruise bench-thesis bench-lost bench-live bench-scale clean fuzz

setup:
	@bash scripts/setup.sh

build: setup
	$(CARGO) build $(BUILD) --workspace --bins

test: build
	$(CARGO) test $(BUILD) --workspace

# The main job on the embedded default: compile the sample range world, simulate one approach
# of the seed-replica suite with rendered frames, validate it, and fly it with vision (tight),
# free inertial alongside.
demo: build
	target/release/vworld build worlds/range/range.toml -o build/range.vw
	$(VANSPR) sim scenarios/seed-replica.toml --run tower-00 --out $(DEMO)
	$(VANSPR) check-log $(DEMO)/tower-00
	$(VANSPR) fly --log $(DEMO)/tower-00 --world build/range.vw --out $(DEMO)/tight

clean:
	$(CARGO) clean
	rm -rf build

# Everything: speed figures, meshing, vision, the 15-run seed-replica suite flown free
# inertial, grid, and tight on both front ends (classic, then tracking, side by side, with
# where each one's time goes), the fault suite on its first three runs and the known-points
# straight suite: 5 min 28 s and 5 min 50 s here with the suite simulated, 8 min 11 s with
# the machine under load (about 9 more to simulate it first). bench-quick: the suite's first two runs only (about 40 s with the suite simulated).
bench: build
	$(CARGO) run $(BUILD) -q -p vanspr-bench

bench-quick: build
	$(CARGO) run $(BUILD) -q -p vanspr-bench -- suite 2

# The thesis suite (scenarios/thesis.toml): table 4.2's weapon profiles from 4,100 ft
# with the thesis's handoff errors, flown free inertial, grid (thesis schedule), grid on the
# thesis's flat world and tight, in the layout of table 5.2 beside the thesis's own figures
# (32 minutes here: about 20 to simulate the first time, cached after, and 12 to fly). Outside
# `make bench`.
bench-thesis: build
	$(CARGO) run $(BUILD) -q -p vanspr-bench -- thesis

# The demo run flown as a replay and with --realtime side by side: frame latency against the
# frame interval, output age, and the two nav.csv compared (about a minute; docs/live.md).
# Outside `make bench`.
bench-live: build
	$(CARGO) run $(BUILD) -q -p vanspr-bench -- live

# Lost handoffs: scenarios/lost-approach.toml, lost by 0.5 to 3 km, beside the same
# runs handed off to 15 m (scenarios/lost-approach-15m.toml); global capture's table.
bench-lost: build
	$(CARGO) run $(BUILD) -q -p vanspr-bench -- lost

# Worlds at scale: the demo run flown over the range world held whole, within a small memory
# budget, as 16 tile jobs, and with its inset at 0.25 m held whole, windowed and as 16 tile
# jobs, then tile jobs' peak memory and time (docs/scale.md; about 2 minutes here); worlds of
# 4, 64 and 1,024 km^2 of 1 m imagery and a 96 km corridor on the origin's lattices, built as
# tile jobs and flown by scenarios/footprint-cruise.toml's run and the demo run, and again
# over a 10 m GeoTIFF relief read by window (about 8 minutes, 8 GB of disk in
# build/bench-scale); then how long a package of 30,000 and of
# 1,000,000 objects takes to open (the sample range world's objects multiplied; about 20 s,
# 3.6 GB of memory at the peak).
bench-scale: build
	$(CARGO) run $(BUILD) -q -p vanspr-bench -- scale
	$(CARGO) run $(BUILD) -q -p vanspr-bench -- scale-areas
	$(CARGO) run $(BUILD) -q -p vanspr-bench -- package-open 30000 1000000

# The cruise suite (table 4.1 at 500 ft; scenarios/seed-cruise.toml), outside `make bench`.
bench-cruise: build
	$(CARGO) run $(BUILD) -q -p vanspr-bench -- cruise

# A one-node Slurm cluster on this machine (Slurm and munge from Debian's packages, installed
# if missing; root or sudo needed): the 60-run Monte Carlo campaign (campaigns/monte-carlo.toml)
# through the local engine and through sbatch, checked equal byte for byte (results.json and
# every nav.csv), the range world built as 16 tile jobs here and through sbatch (the same
# bytes), then the cluster stopped. CAMPAIGN=file picks another. Not part of make test.
test-cluster: build
	@bash scripts/cluster.sh test

# Fuzzing (cargo fuzz, libFuzzer, nightly): each target for FUZZ_SECONDS (default 400), as many
# at a time as there are cores (about 24 minutes for the seven on two, after a first build of
# about 10). Finds go to fuzz/regressions, which make test replays. Not part of make test.
FUZZ_SECONDS ?= 400
FUZZ_TARGETS := package runlog_csv runlog_text manifest frame mesh log_folder flight_record
fuzz: setup
	@bash scripts/fuzz.sh $(FUZZ_SECONDS) $(FUZZ_TARGETS)
