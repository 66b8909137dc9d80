# mavis: `make demo` runs the pipeline on the built-in site, `make test` builds and tests.
# Both install missing Debian packages first (make deps).

BUILD ?= build
JOBS ?= $(shell nproc)
CMAKE_FLAGS ?=
CTEST_FLAGS ?=

# Everything the build, tests and demo need, from Debian 12.
DEBIAN_PACKAGES = g++ cmake make ccache pkg-config \
  libeigen3-dev libcli11-dev nlohmann-json3-dev libspdlog-dev libfmt-dev libyaml-cpp-dev libssl-dev libtbb-dev \
  libopencv-dev libpng-dev libjpeg-dev libceres-dev libsuitesparse-dev libembree-dev libpcl-dev \
  libegl-dev libgl-dev libegl-mesa0 libgl1-mesa-dri \
  libgtest-dev libgmock-dev libbenchmark-dev libexpat1-dev chromium
# A one-node Slurm for the tests labelled slurm (scripts/slurm-local).
SLURM_PACKAGES = slurmctld slurmd slurm-client munge
# Peers the benchmarks compare against (not needed for build or tests).
BENCH_PACKAGES = libompl-dev colmap python3-numpy python3-scipy python3-pil python3-opencv python3-torch

.PHONY: all deps bench-deps build test test-fast test-asan test-asan-fast test-tsan demo bench clean fuzz-deps fuzz-build fuzz fuzz-smoke

all: build

deps:
	@scripts/ensure-packages $(DEBIAN_PACKAGES) $(SLURM_PACKAGES)

bench-deps:
	@scripts/ensure-packages $(BENCH_PACKAGES)

$(BUILD)/CMakeCache.txt:
	cmake -S . -B $(BUILD) -DCMAKE_BUILD_TYPE=Release $(CMAKE_FLAGS)

build: deps $(BUILD)/CMakeCache.txt
	cmake --build $(BUILD) -j $(JOBS)

test: build
	cd $(BUILD) && ctest --output-on-failure -j $(JOBS) $(CTEST_FLAGS)

# AddressSanitizer + UBSan build of everything but the benchmarks, in build-asan (-O1 with line
# tables: quicker to build, and ASan's reports name the line); runs the unit tests (not the slow
# label) with any sanitizer report failing the test.
ASAN_BUILD ?= build-asan
SANITIZER_ENV = ASAN_OPTIONS=detect_leaks=1:abort_on_error=1:detect_stack_use_after_return=1 \
  LSAN_OPTIONS=suppressions=$(CURDIR)/tests/sanitizers/lsan.supp:print_suppressions=0 \
  UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1:suppressions=$(CURDIR)/tests/sanitizers/ubsan.supp

$(ASAN_BUILD)/CMakeCache.txt:
	cmake -S . -B $(ASAN_BUILD) -DCMAKE_BUILD_TYPE=RelWithDebInfo '-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O1 -g1 -DNDEBUG' \
	  -DASAN=ON -DMAVIS_BENCHMARKS=OFF $(CMAKE_FLAGS)

test-asan: deps $(ASAN_BUILD)/CMakeCache.txt
	cmake --build $(ASAN_BUILD) -j $(JOBS)
	cd $(ASAN_BUILD) && $(SANITIZER_ENV) ctest --output-on-failure -j $(JOBS) -LE slow $(CTEST_FLAGS)

# CI's share of it: the parsers and formats (core, datasets, quality), whose libraries build
# in minutes; the whole of test-asan needs a second build of everything (PCL, Ceres).
ASAN_FAST_TESTS = core_test tum_test capture_log_test cloud_test s3dis_test colmap_test nerfstudio_test formats_test import_test quality_test
test-asan-fast: deps $(ASAN_BUILD)/CMakeCache.txt
	cmake --build $(ASAN_BUILD) -j $(JOBS) --target $(ASAN_FAST_TESTS)
	cd $(ASAN_BUILD) && $(SANITIZER_ENV) ctest --output-on-failure -j $(JOBS) \
	  -R '^($(subst $(eval) ,|,$(strip $(ASAN_FAST_TESTS))))$$' $(CTEST_FLAGS)

# ThreadSanitizer build (clang-16) in build-tsan, like build-asan, of the stage engine's tests: the
# local executor's worker threads, and the Slurm executor with this test binary as its jobs.
# clang-16 and its runtimes come with the fuzz build's packages. Any report fails the test (TSan
# exits 66). Debian's clang-16 runtime looks for llvm-16's symbolizer, which is not installed;
# another version's names the lines as well.
TSAN_BUILD ?= build-tsan
TSAN_TESTS = pipeline_engine_test pipeline_slurm_test
LLVM_SYMBOLIZER ?= $(firstword $(wildcard /usr/lib/llvm-16/bin/llvm-symbolizer /usr/bin/llvm-symbolizer))
TSAN_ENV = TSAN_OPTIONS=second_deadlock_stack=1$(if $(LLVM_SYMBOLIZER),:external_symbolizer_path=$(LLVM_SYMBOLIZER))

$(TSAN_BUILD)/CMakeCache.txt:
	cmake -S . -B $(TSAN_BUILD) -DCMAKE_BUILD_TYPE=RelWithDebInfo '-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O1 -g1 -DNDEBUG' \
	  -DTSAN=ON -DMAVIS_BENCHMARKS=OFF -DCMAKE_C_COMPILER=clang-16 -DCMAKE_CXX_COMPILER=clang++-16 $(CMAKE_FLAGS)

test-tsan: fuzz-deps $(TSAN_BUILD)/CMakeCache.txt
	cmake --build $(TSAN_BUILD) -j $(JOBS) --target $(TSAN_TESTS)
	cd $(TSAN_BUILD) && $(TSAN_ENV) ctest --output-on-failure -j $(JOBS) \
	  -R '^($(subst $(eval) ,|,$(strip $(TSAN_TESTS))))$$' $(CTEST_FLAGS)

# Unit tests only: the slow end-to-end label is skipped.
test-fast: build
	cd $(BUILD) && ctest --output-on-failure -j $(JOBS) -LE slow $(CTEST_FLAGS)

demo: build
	$(BUILD)/mavis demo --work work/demo

bench: bench-deps build
	benchmarks/run-all $(BUILD)

# libFuzzer targets of every parser (docs/fuzzing.md), in their own clang build; one target at a
# time on one core. FUZZ_SECONDS per target, or FUZZ_RUNS executions per target instead;
# FUZZ_TARGETS to pick some (default all); FUZZ_JSON=FILE to write the results as JSON.
FUZZ_BUILD ?= build-fuzz
FUZZ_SECONDS ?= 60
FUZZ_RUNS ?=
FUZZ_TARGETS ?=
FUZZ_JSON ?=
FUZZ_PACKAGES = clang-16 libclang-rt-16-dev

fuzz-deps: deps
	@scripts/ensure-packages $(FUZZ_PACKAGES)

$(FUZZ_BUILD)/CMakeCache.txt:
	cmake -S . -B $(FUZZ_BUILD) -DMAVIS_FUZZ=ON -DCMAKE_BUILD_TYPE=Debug \
	  -DCMAKE_C_COMPILER=clang-16 -DCMAKE_CXX_COMPILER=clang++-16

fuzz-build: fuzz-deps $(FUZZ_BUILD)/CMakeCache.txt
	cmake --build $(FUZZ_BUILD) --target fuzzers -j $(JOBS)

fuzz: fuzz-build
	tests/fuzz/run-fuzzers $(FUZZ_BUILD) $(if $(FUZZ_RUNS),--runs $(FUZZ_RUNS),--seconds $(FUZZ_SECONDS)) \
	  $(if $(FUZZ_JSON),--json $(FUZZ_JSON)) $(FUZZ_TARGETS)

# For CI: 10 s per target (about two minutes of fuzzing after the build).
fuzz-smoke:
	$(MAKE) fuzz FUZZ_SECONDS=10 FUZZ_RUNS=

clean:
	rm -rf $(BUILD)
