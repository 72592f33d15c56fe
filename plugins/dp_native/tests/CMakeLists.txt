# dp_native tests. The parity tests compare the plugin, loaded through the server's loader, with
# the PyTorch reference on fixtures that make_parity_fixtures.py writes at test time; they skip
# when python3 with torch is missing. OMNID_DP_NATIVE_ISA=baseline keeps the served library on its
# own (baseline) code; the x86-64-v3 build is tested by path, and the dispatch itself once without
# the variable.
omnid_add_parity_tests(omnid_dp_native_parity_tests PLUGIN dp_native SOURCE dp_native_parity_test.cc
                       FIXTURE_SCRIPT make_parity_fixtures.py FIXTURE_DEFINE DP_NATIVE_FIXTURE_DIR
                       PREFIX dp_native_parity. ENVIRONMENT OMNID_DP_NATIVE_ISA=baseline)
add_test(NAME dp_native_parity.IsaDispatch.WithoutOverride
         COMMAND omnid_dp_native_parity_tests --gtest_filter=IsaDispatch.*)
# The BEV projection and sampling tests call the encoder's functions directly.
target_sources(omnid_dp_native_parity_tests PRIVATE ../bev_encoder.cc ../obs_encoder.cc ../layers.cc
                                                    ../weight_loader.cc ../expert_config.cc)
target_link_libraries(omnid_dp_native_parity_tests PRIVATE Eigen3::Eigen)
