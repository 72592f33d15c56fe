# Benchmarks. Each target lives in its own file; more may be added beside these.
include(${CMAKE_CURRENT_SOURCE_DIR}/dp_native_bench.cmake OPTIONAL)
