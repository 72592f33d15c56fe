#include "isa_dispatch.h"

#include <dlfcn.h>

#include <cstdlib>
#include <cstring>
#include <string>

namespace omnid::dp_native {
namespace {

constexpr const char* kV3Library = "dp_native/libomnid_dp_native_x86_64_v3.so";

}  // namespace

const omnid_plugin* choose_isa(const omnid_plugin* baseline) {
  const char* force = std::getenv("OMNID_DP_NATIVE_ISA");
  if (force != nullptr && std::strcmp(force, "baseline") == 0) return baseline;
  if (!cpu_has_v3()) return baseline;
  Dl_info self{};
  if (dladdr(reinterpret_cast<const void*>(&choose_isa), &self) == 0 || self.dli_fname == nullptr)
    return baseline;
  std::string dir = self.dli_fname;
  const size_t slash = dir.rfind('/');
  dir = slash == std::string::npos ? "." : dir.substr(0, slash);
  // Never closed: the server uses the table until it closes this library, and a reload opens
  // the same (reference-counted) handle again.
  void* handle = dlopen((dir + "/" + kV3Library).c_str(), RTLD_NOW | RTLD_LOCAL);
  if (handle == nullptr) return baseline;
  auto entry = reinterpret_cast<omnid_plugin_entry_fn>(dlsym(handle, OMNID_ENTRY_SYMBOL));
  const omnid_plugin* table = entry ? entry() : nullptr;
  if (table == nullptr || table->abi_major != baseline->abi_major ||
      table->abi_minor != baseline->abi_minor || table->kind != baseline->kind)
    return baseline;
  return table;
}

}  // namespace omnid::dp_native
