# Benchmarks. Each target lives in its own file; more may be added beside these.
include(${CMAKE_CURRENT_SOURCE_DIR}/dp_native_bench.cmake OPTIONAL)

# --- omnid-bench (many robots on one host; issue 6) -- owned by bench/omnid_bench/ ---
add_subdirectory(omnid_bench)
