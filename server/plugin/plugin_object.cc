#include "plugin/plugin_object.h"

namespace omnid {

Status FromPlugin(omnid_status rc, const std::string& what, const PluginError& e) {
  const std::string message = what + ": " + e.str();
  switch (rc) {
    case OMNID_OK: return Status::Ok();
    case OMNID_ERR_INVALID_ARGUMENT: return InvalidArgument(message);
    case OMNID_ERR_UNSUPPORTED: return Status(StatusCode::kUnimplemented, message);
    default: return Internal(message);
  }
}

Status OpenPlugin(const std::string& plugin, const std::vector<std::string>& dirs,
                  omnid_plugin_kind kind, const std::string& who,
                  std::shared_ptr<PluginLibrary>* out) {
  std::string path;
  if (Status s = FindPlugin(plugin, dirs, &path); !s.ok())
    return Internal(who + ": " + s.message());
  std::shared_ptr<PluginLibrary> lib;
  if (Status s = PluginLibrary::Open(path, &lib); !s.ok())
    return Internal(who + ": " + s.message());
  if (lib->table().kind != kind)
    return Internal(who + ": plugin " + path + " is not " +
                    (kind == OMNID_PLUGIN_EXPERT ? "an expert" : "a gate") + " plugin");
  *out = std::move(lib);
  return Status::Ok();
}

PluginObject::PluginObject(std::string name, std::shared_ptr<PluginLibrary> library,
                           void (*destroy)(void*))
    : name_(std::move(name)),
      plugin_name_(library->table().name ? library->table().name : ""),
      library_(std::move(library)),
      destroy_(destroy),
      thread_safe_(library_->table().thread_safe != 0) {}

PluginObject::~PluginObject() {
  if (instance_ != nullptr && destroy_ != nullptr) destroy_(instance_);
}

}  // namespace omnid
