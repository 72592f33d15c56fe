// The plugin SDK's safetensors reader from bytes: every file it accepts can be read whole, as
// floats and (for integer tensors) as integers, without reading outside the buffer.
#include <cstdint>
#include <stdexcept>
#include <string>

#include "omnid_safetensors.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* bytes, size_t size) {
  try {
    const auto f = omnid::sdk::SafetensorsFile::Parse(
        "fuzz", std::string(reinterpret_cast<const char*>(bytes), size));
    for (const auto& [name, e] : f.tensors()) {
      (void)f.floats(name);
      if (e.dtype == "I64" || e.dtype == "I32") (void)f.ints(name);
    }
  } catch (const std::runtime_error&) {
  }
  return 0;
}
