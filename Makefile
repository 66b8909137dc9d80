# mavis: `make demo` runs the pipeline on the built-in site, `make test` builds and tests.
# Both install missing Debian packages first (make deps).

BUILD ?= build
JOBS ?= $(shell nproc)
CMAKE_FLAGS ?=
CTEST_FLAGS ?=

# Everything the build, tests and demo need, from Debian 12.
DEBIAN_PACKAGES = g++ cmake make ccache pkg-config \
  libeigen3-dev libcli11-dev nlohmann-json3-dev libspdlog-dev libfmt-dev libyaml-cpp-dev libssl-dev libtbb-dev \
  libopencv-dev libceres-dev libsuitesparse-dev libembree-dev libpcl-dev \
  libegl-dev libgl-dev libegl-mesa0 libgl1-mesa-dri \
  libgtest-dev libgmock-dev libbenchmark-dev
# Peers the benchmarks compare against (not needed for build or tests).
BENCH_PACKAGES = libompl-dev colmap python3-numpy python3-scipy python3-pil python3-opencv python3-torch

.PHONY: all deps bench-deps build test test-fast demo bench clean

all: build

deps:
	@scripts/ensure-packages $(DEBIAN_PACKAGES)

bench-deps:
	@scripts/ensure-packages $(BENCH_PACKAGES)

$(BUILD)/CMakeCache.txt:
	cmake -S . -B $(BUILD) -DCMAKE_BUILD_TYPE=Release $(CMAKE_FLAGS)

build: deps $(BUILD)/CMakeCache.txt
	cmake --build $(BUILD) -j $(JOBS)

test: build
	cd $(BUILD) && ctest --output-on-failure -j $(JOBS) $(CTEST_FLAGS)

# Unit tests only: the slow end-to-end label is skipped.
test-fast: build
	cd $(BUILD) && ctest --output-on-failure -j $(JOBS) -LE slow $(CTEST_FLAGS)

demo: build
	$(BUILD)/mavis demo --work work/demo

bench: bench-deps build
	benchmarks/run-all $(BUILD)

clean:
	rm -rf $(BUILD)
