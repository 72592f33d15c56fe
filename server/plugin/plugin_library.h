// PluginLibrary: one dlopen'ed plugin shared library and its verified entry table.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "common/status.h"
#include "omnid_plugin.h"

namespace omnid {

class PluginLibrary {
 public:
  ~PluginLibrary();
  PluginLibrary(const PluginLibrary&) = delete;
  PluginLibrary& operator=(const PluginLibrary&) = delete;

  // Opens `path` and checks its entry table. Refusals name the file and the cause: a library
  // that cannot be opened, a missing omnid_plugin_entry, a major ABI version other than the
  // server's, a minor newer than the server's, or an incomplete table.
  static Status Open(const std::string& path, std::shared_ptr<PluginLibrary>* out);

  const omnid_plugin& table() const { return *table_; }
  const std::string& path() const { return path_; }

 private:
  PluginLibrary() = default;
  void* handle_ = nullptr;
  const omnid_plugin* table_ = nullptr;
  std::string path_;
};

// Finds libomnid_<name>.so in the search folders (or takes `name` as a path if it has a '/').
Status FindPlugin(const std::string& name, const std::vector<std::string>& dirs, std::string* path);

}  // namespace omnid
