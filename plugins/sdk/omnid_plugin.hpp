// Header-only C++ helper over the C ABI in omnid_plugin.h.
//
// Write a class derived from omnid::sdk::Expert (or Gate), then expose it with
// OMNID_EXPERT_PLUGIN(MyExpert, "name", "version", thread_safe). The helper turns exceptions into
// omnid_status values with the exception's message, so plugin code may simply throw.
#pragma once

#include <cstdio>
#include <cstring>
#include <exception>
#include <memory>
#include <new>
#include <stdexcept>
#include <string>
#include <string_view>
#include <type_traits>

#include "omnid_plugin.h"

namespace omnid::sdk {

// Throw to fail a call with OMNID_ERR_INVALID_ARGUMENT instead of OMNID_ERR_INTERNAL.
class InvalidArgument : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Thrown by the optional calls a plugin does not override (OMNID_ERR_UNSUPPORTED).
class Unsupported : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

inline void write_error(omnid_error* err, std::string_view message) {
  if (err == nullptr || err->message == nullptr || err->capacity == 0) return;
  const size_t n = message.size() < err->capacity - 1 ? message.size() : err->capacity - 1;
  std::memcpy(err->message, message.data(), n);
  err->message[n] = '\0';
}

// Runs fn, mapping exceptions to a status and message. Never lets an exception cross the ABI.
template <typename Fn>
omnid_status guarded(omnid_error* err, Fn&& fn) noexcept {
  try {
    fn();
    return OMNID_OK;
  } catch (const InvalidArgument& e) {
    write_error(err, e.what());
    return OMNID_ERR_INVALID_ARGUMENT;
  } catch (const Unsupported& e) {
    write_error(err, e.what());
    return OMNID_ERR_UNSUPPORTED;
  } catch (const std::bad_alloc&) {
    write_error(err, "out of memory");
    return OMNID_ERR_INTERNAL;
  } catch (const std::exception& e) {
    write_error(err, e.what());
    return OMNID_ERR_INTERNAL;
  } catch (...) {
    write_error(err, "unknown exception");
    return OMNID_ERR_INTERNAL;
  }
}

// Finds the input tensor a plugin declared under `name`; throws if the server did not pass it.
inline const omnid_tensor& input(const omnid_observation_batch& obs, std::string_view name) {
  for (int32_t i = 0; i < obs.n_inputs; ++i) {
    if (obs.inputs[i].name != nullptr && name == obs.inputs[i].name) return obs.inputs[i];
  }
  throw InvalidArgument("missing input '" + std::string(name) + "'");
}

inline int64_t element_count(const omnid_tensor& t) {
  int64_t n = 1;
  for (int32_t i = 0; i < t.ndim; ++i) n *= t.shape[i];
  return n;
}

// An expert: implement info, encode and the prediction call of its family (predict for DDPM,
// predict_level for the others; info().family says which). Experts whose encoder works per frame
// set info().frame_dim and implement encode_frame and combine_frames. Constructed from the create
// arguments.
class Expert {
 public:
  virtual ~Expert() = default;
  // The returned info (and what it points to) must stay valid for the expert's lifetime.
  virtual const omnid_expert_info& info() const = 0;
  virtual void encode(const omnid_observation_batch& obs, float* out_cond) = 0;
  virtual void predict(int64_t /*batch*/, const float* /*x_t*/, const int64_t* /*t*/,
                       const float* /*cond*/, float* /*out*/) {
    throw Unsupported("predict: this expert is not of the DDPM family");
  }
  virtual void predict_level(int64_t /*batch*/, const float* /*x*/, const float* /*level*/,
                             const float* /*cond*/, float* /*out*/) {
    throw Unsupported("predict_level: this expert is of the DDPM family");
  }
  virtual void encode_frame(const omnid_observation_batch& /*obs*/, float* /*out_frames*/) {
    throw Unsupported("encode_frame: this expert does not encode per frame");
  }
  virtual void combine_frames(int64_t /*batch*/, const float* /*frames*/, float* /*out_cond*/) {
    throw Unsupported("combine_frames: this expert does not encode per frame");
  }
  // ABI 1.4, optional: the model output's vector-Jacobian product with respect to x (the table's
  // vjp is offered only when a subclass overrides this). level[b] is the DDPM timestep as a
  // float, or the family's noise level.
  virtual void vjp(int64_t /*batch*/, const float* /*x*/, const float* /*level*/,
                   const float* /*cond*/, const float* /*cotangent*/, float* /*out_grad*/) {
    throw Unsupported("vjp: this expert offers no vector-Jacobian product");
  }
};

class Gate {
 public:
  virtual ~Gate() = default;
  virtual const omnid_gate_info& info() const = 0;
  virtual void weights(const omnid_observation_batch& obs, const float* const* conds,
                       float* out_weights) = 0;
  // A gate that keeps per-robot state reports it here (ABI 1.2); the default: none.
  virtual omnid_state_stats state_stats() { return {}; }
};

template <typename T>
struct ExpertTable {
  static omnid_status create(const omnid_create_args* args, void** out, omnid_error* err) {
    return guarded(err, [&] { *out = static_cast<Expert*>(new T(*args)); });
  }
  static omnid_status describe(void* e, omnid_expert_info* out, omnid_error* err) {
    return guarded(err, [&] { *out = static_cast<Expert*>(e)->info(); });
  }
  static omnid_status encode(void* e, const omnid_observation_batch* obs, float* cond,
                             omnid_error* err) {
    return guarded(err, [&] { static_cast<Expert*>(e)->encode(*obs, cond); });
  }
  static omnid_status predict(void* e, int64_t batch, const float* x_t, const int64_t* t,
                              const float* cond, float* out, omnid_error* err) {
    return guarded(err, [&] { static_cast<Expert*>(e)->predict(batch, x_t, t, cond, out); });
  }
  static void destroy(void* e) { delete static_cast<Expert*>(e); }
  static omnid_status predict_level(void* e, int64_t batch, const float* x, const float* level,
                                    const float* cond, float* out, omnid_error* err) {
    return guarded(err,
                   [&] { static_cast<Expert*>(e)->predict_level(batch, x, level, cond, out); });
  }
  static omnid_status encode_frame(void* e, const omnid_observation_batch* obs, float* out,
                                   omnid_error* err) {
    return guarded(err, [&] { static_cast<Expert*>(e)->encode_frame(*obs, out); });
  }
  static omnid_status combine_frames(void* e, int64_t batch, const float* frames, float* cond,
                                     omnid_error* err) {
    return guarded(err, [&] { static_cast<Expert*>(e)->combine_frames(batch, frames, cond); });
  }
  static omnid_status vjp(void* e, int64_t batch, const float* x, const float* level,
                          const float* cond, const float* cotangent, float* out, omnid_error* err) {
    return guarded(err,
                   [&] { static_cast<Expert*>(e)->vjp(batch, x, level, cond, cotangent, out); });
  }
  // vjp is in the table only when T overrides Expert::vjp.
  static constexpr bool kHasVjp = !std::is_same_v<decltype(&T::vjp), decltype(&Expert::vjp)>;
  static constexpr omnid_expert_api api{&create,       &describe,       &encode,
                                        &predict,      &destroy,        &predict_level,
                                        &encode_frame, &combine_frames, kHasVjp ? &vjp : nullptr};
};

template <typename T>
struct GateTable {
  static omnid_status create(const omnid_create_args* args, void** out, omnid_error* err) {
    return guarded(err, [&] { *out = static_cast<Gate*>(new T(*args)); });
  }
  static omnid_status describe(void* g, omnid_gate_info* out, omnid_error* err) {
    return guarded(err, [&] { *out = static_cast<Gate*>(g)->info(); });
  }
  static omnid_status weights(void* g, const omnid_observation_batch* obs,
                              const float* const* conds, float* out, omnid_error* err) {
    return guarded(err, [&] { static_cast<Gate*>(g)->weights(*obs, conds, out); });
  }
  static void destroy(void* g) { delete static_cast<Gate*>(g); }
  static omnid_status state_stats(void* g, omnid_state_stats* out, omnid_error* err) {
    return guarded(err, [&] { *out = static_cast<Gate*>(g)->state_stats(); });
  }
  static constexpr omnid_gate_api api{&create, &describe, &weights, &destroy, &state_stats};
};

}  // namespace omnid::sdk

// Defines the plugin's one exported symbol for an Expert subclass.
#define OMNID_EXPERT_PLUGIN(Class, Name, Version, ThreadSafe)              \
  extern "C" OMNID_EXPORT const omnid_plugin* omnid_plugin_entry(void) {   \
    static const omnid_plugin plugin{OMNID_ABI_MAJOR,                      \
                                     OMNID_ABI_MINOR,                      \
                                     OMNID_PLUGIN_EXPERT,                  \
                                     Name,                                 \
                                     Version,                              \
                                     ThreadSafe,                           \
                                     &omnid::sdk::ExpertTable<Class>::api, \
                                     nullptr};                             \
    return &plugin;                                                        \
  }

// Defines the plugin's one exported symbol for a Gate subclass.
#define OMNID_GATE_PLUGIN(Class, Name, Version, ThreadSafe)                                       \
  extern "C" OMNID_EXPORT const omnid_plugin* omnid_plugin_entry(void) {                          \
    static const omnid_plugin plugin{                                                             \
        OMNID_ABI_MAJOR, OMNID_ABI_MINOR, OMNID_PLUGIN_GATE, Name,                                \
        Version,         ThreadSafe,      nullptr,           &omnid::sdk::GateTable<Class>::api}; \
    return &plugin;                                                                               \
  }
