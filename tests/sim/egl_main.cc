// Runs the rendering tests with the EGL backend (skipped where EGL has no device).
#include <gtest/gtest.h>

#include <cstdlib>

int main(int argc, char** argv) {
  setenv("OMNID_SIM_GL", "egl", 1);
  ::testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
