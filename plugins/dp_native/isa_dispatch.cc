#include "isa_dispatch.h"

#include <dlfcn.h>

#include <cstdlib>
#include <cstring>
#include <string>

namespace omnid::dp_native {
namespace {

struct Level {
  const char* name;  // as OMNID_DP_NATIVE_ISA names it
  const char* library;
  bool (*runs)();
};

// Highest first.
constexpr Level kLevels[] = {
    {"x86-64-v4", "dp_native/libomnid_dp_native_x86_64_v4.so", &cpu_has_v4},
    {"x86-64-v3", "dp_native/libomnid_dp_native_x86_64_v3.so", &cpu_has_v3},
};

std::string OwnDirectory() {
  Dl_info self{};
  if (dladdr(reinterpret_cast<const void*>(&choose_isa), &self) == 0 || self.dli_fname == nullptr)
    return "";
  std::string dir = self.dli_fname;
  const size_t slash = dir.rfind('/');
  return slash == std::string::npos ? "." : dir.substr(0, slash);
}

const omnid_plugin* Open(const std::string& path, const omnid_plugin* baseline) {
  // Never closed: the server uses the table until it closes this library, and a reload opens
  // the same (reference-counted) handle again.
  void* handle = dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
  if (handle == nullptr) return nullptr;
  auto entry = reinterpret_cast<omnid_plugin_entry_fn>(dlsym(handle, OMNID_ENTRY_SYMBOL));
  const omnid_plugin* table = entry ? entry() : nullptr;
  if (table == nullptr || table->abi_major != baseline->abi_major ||
      table->abi_minor != baseline->abi_minor || table->kind != baseline->kind)
    return nullptr;
  return table;
}

}  // namespace

const omnid_plugin* choose_isa(const omnid_plugin* baseline) {
  const char* cap = std::getenv("OMNID_DP_NATIVE_ISA");
  if (cap != nullptr && std::strcmp(cap, "baseline") == 0) return baseline;
  const std::string dir = OwnDirectory();
  if (dir.empty()) return baseline;
  bool allowed = cap == nullptr || *cap == '\0';
  for (const Level& level : kLevels) {
    allowed = allowed || std::strcmp(cap, level.name) == 0;
    if (!allowed || !level.runs()) continue;
    if (const omnid_plugin* table = Open(dir + "/" + level.library, baseline)) return table;
  }
  return baseline;
}

}  // namespace omnid::dp_native
