#include "plugin/plugin_library.h"

#include <dlfcn.h>

#include <filesystem>

namespace omnid {

PluginLibrary::~PluginLibrary() {
  if (handle_ != nullptr) dlclose(handle_);
}

Status PluginLibrary::Open(const std::string& path, std::shared_ptr<PluginLibrary>* out) {
  auto lib = std::shared_ptr<PluginLibrary>(new PluginLibrary());
  lib->path_ = path;
  // RTLD_LOCAL keeps each plugin's symbols to itself; RTLD_NOW reports missing symbols here.
  lib->handle_ = dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
  if (lib->handle_ == nullptr) {
    const char* e = dlerror();
    return Internal("plugin " + path + ": cannot open: " + (e ? e : "unknown error"));
  }
  dlerror();
  void* sym = dlsym(lib->handle_, OMNID_ENTRY_SYMBOL);
  if (sym == nullptr) {
    return Internal("plugin " + path + ": missing entry symbol " OMNID_ENTRY_SYMBOL);
  }
  auto entry = reinterpret_cast<omnid_plugin_entry_fn>(sym);
  lib->table_ = entry();
  if (lib->table_ == nullptr) return Internal("plugin " + path + ": entry returned no table");
  const omnid_plugin& t = *lib->table_;
  const std::string versions =
      "plugin ABI " + std::to_string(t.abi_major) + "." + std::to_string(t.abi_minor) +
      ", server ABI " + std::to_string(OMNID_ABI_MAJOR) + "." + std::to_string(OMNID_ABI_MINOR);
  if (t.abi_major != OMNID_ABI_MAJOR) {
    return Internal("plugin " + path + ": ABI major version mismatch (" + versions + ")");
  }
  if (t.abi_minor > OMNID_ABI_MINOR) {
    return Internal("plugin " + path + ": plugin built for a newer ABI minor version (" + versions +
                    ")");
  }
  if (t.kind == OMNID_PLUGIN_EXPERT) {
    const omnid_expert_api* a = t.expert;
    // ABI 1.1 experts of the EDM, consistency and flow families may offer predict_level alone.
    const bool predicts = a != nullptr && (a->predict || (t.abi_minor >= 1 && a->predict_level));
    if (a == nullptr || !a->create || !a->describe || !a->encode || !predicts || !a->destroy)
      return Internal("plugin " + path + ": expert table is missing a required function");
  } else if (t.kind == OMNID_PLUGIN_GATE) {
    const omnid_gate_api* g = t.gate;
    if (g == nullptr || !g->create || !g->describe || !g->weights || !g->destroy)
      return Internal("plugin " + path + ": gate table is missing a required function");
  } else {
    return Internal("plugin " + path + ": unknown plugin kind " + std::to_string(t.kind));
  }
  *out = std::move(lib);
  return Status::Ok();
}

Status FindPlugin(const std::string& name, const std::vector<std::string>& dirs,
                  std::string* path) {
  namespace fs = std::filesystem;
  std::error_code ec;  // a name the OS refuses (too long) is "not found", not an exception
  if (name.find('/') != std::string::npos) {
    if (!fs::exists(name, ec)) return NotFound("plugin file " + name + " does not exist");
    *path = name;
    return Status::Ok();
  }
  const std::string file = "libomnid_" + name + ".so";
  std::string searched;
  for (const auto& d : dirs) {
    const fs::path p = fs::path(d) / file;
    if (fs::exists(p, ec)) {
      *path = p.string();
      return Status::Ok();
    }
    searched += (searched.empty() ? "" : ", ") + d;
  }
  return NotFound("plugin '" + name + "': " + file + " not found in plugin_dirs [" + searched +
                  "]");
}

}  // namespace omnid
