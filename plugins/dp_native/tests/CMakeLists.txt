# dp_native tests. The parity tests compare the plugin, loaded through the server's loader, with
# the PyTorch reference on fixtures that make_parity_fixtures.py writes at test time; they skip
# when python3 with torch is missing. OMNID_DP_NATIVE_ISA=baseline keeps the served library on its
# own (baseline) code; the x86-64-v3 and x86-64-v4 builds are tested by path, and the dispatch
# itself without the variable and capped at x86-64-v3.
omnid_add_parity_tests(omnid_dp_native_parity_tests PLUGIN dp_native SOURCE dp_native_parity_test.cc
                       FIXTURE_SCRIPT make_parity_fixtures.py FIXTURE_DEFINE DP_NATIVE_FIXTURE_DIR
                       PREFIX dp_native_parity. ENVIRONMENT OMNID_DP_NATIVE_ISA=baseline)
add_test(NAME dp_native_parity.IsaDispatch.WithoutOverride
         COMMAND omnid_dp_native_parity_tests --gtest_filter=IsaDispatch.*)
add_test(NAME dp_native_parity.IsaDispatch.CappedAtV3
         COMMAND omnid_dp_native_parity_tests --gtest_filter=IsaDispatch.*)
set_tests_properties(dp_native_parity.IsaDispatch.CappedAtV3 PROPERTIES ENVIRONMENT OMNID_DP_NATIVE_ISA=x86-64-v3)
# The BEV projection and sampling tests call the encoder's functions directly.
target_sources(omnid_dp_native_parity_tests PRIVATE dp_native_runtime_test.cc ../bev_encoder.cc ../obs_encoder.cc ../layers.cc ../bf16_gemm.cc
                                                    ../weight_loader.cc ../expert_config.cc)
target_link_libraries(omnid_dp_native_parity_tests PRIVATE Eigen3::Eigen)
