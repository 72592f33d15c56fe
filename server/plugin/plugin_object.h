// PluginObject: what experts and gates share: one plugin instance, the library that made it, the
// mutex that serializes calls when the plugin is not thread-safe, and the translation of the ABI's
// status + message into a Status that keeps the plugin's code (INVALID_ARGUMENT stays
// INVALID_ARGUMENT, UNSUPPORTED becomes UNIMPLEMENTED, anything else INTERNAL).
#pragma once

#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "common/status.h"
#include "omnid_plugin.h"
#include "plugin/plugin_library.h"

namespace omnid {

// A caller-owned message buffer for one plugin call.
struct PluginError {
  char text[2048] = {0};
  omnid_error err{text, sizeof(text)};
  std::string str() const { return text[0] ? std::string(text) : std::string("(no message)"); }
};

// The Status of a plugin call: its code kept, its message prefixed with `what`.
Status FromPlugin(omnid_status rc, const std::string& what, const PluginError& e);

// Finds and opens libomnid_<plugin>.so and checks that it is of `kind`; `who` prefixes errors
// (e.g. "policy 'p', expert 'a'").
Status OpenPlugin(const std::string& plugin, const std::vector<std::string>& dirs,
                  omnid_plugin_kind kind, const std::string& who,
                  std::shared_ptr<PluginLibrary>* out);

class PluginObject {
 public:
  PluginObject(const PluginObject&) = delete;
  PluginObject& operator=(const PluginObject&) = delete;
  virtual ~PluginObject();

  const std::string& name() const { return name_; }
  const std::string& plugin_name() const { return plugin_name_; }
  const PluginLibrary& library() const { return *library_; }

 protected:
  PluginObject(std::string name, std::shared_ptr<PluginLibrary> library, void (*destroy)(void*));
  // Creates the instance with `create` from a config file; failures carry the plugin's message.
  template <typename CreateFn>
  Status CreateInstance(CreateFn create, const omnid_create_args& args, const std::string& kind) {
    PluginError e;
    const omnid_status rc = create(&args, &instance_, &e.err);
    if (rc != OMNID_OK || instance_ == nullptr) {
      instance_ = nullptr;
      // A config the plugin refuses (an unknown key, a bad value) is the caller's error.
      const std::string message =
          kind + " '" + name_ + "': plugin " + library_->path() + " failed to create: " + e.str();
      return rc == OMNID_ERR_INVALID_ARGUMENT ? InvalidArgument(message) : Internal(message);
    }
    return Status::Ok();
  }
  // Runs one call (fn(instance, &err) -> omnid_status), serialized if the plugin is not
  // thread-safe. `what` names the call in the error ("encode", "predict").
  template <typename Fn>
  Status Call(const char* what, Fn&& fn) {
    PluginError e;
    omnid_status rc;
    if (thread_safe_) {
      rc = fn(instance_, &e.err);
    } else {
      std::lock_guard<std::mutex> lock(mu_);
      rc = fn(instance_, &e.err);
    }
    if (rc == OMNID_OK) return Status::Ok();
    return FromPlugin(rc, kind_name() + " '" + name_ + "' " + what + " failed", e);
  }
  virtual std::string kind_name() const = 0;

  void* instance_ = nullptr;

 private:
  std::string name_, plugin_name_;
  std::shared_ptr<PluginLibrary> library_;  // outlives instance_
  void (*destroy_)(void*) = nullptr;
  bool thread_safe_ = false;
  std::mutex mu_;
};

}  // namespace omnid
