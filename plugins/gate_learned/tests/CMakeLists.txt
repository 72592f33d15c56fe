# gate_learned tests: parity with the PyTorch gate (omnid_train.gate) on fixtures that
# make_gate_fixtures.py writes at test time; they skip when python3 with torch is missing.
omnid_add_parity_tests(omnid_gate_learned_parity_tests PLUGIN gate_learned SOURCE gate_learned_parity_test.cc
                       FIXTURE_SCRIPT make_gate_fixtures.py FIXTURE_DEFINE GATE_LEARNED_FIXTURE_DIR
                       PREFIX gate_learned_parity. LIBRARIES Threads::Threads)
