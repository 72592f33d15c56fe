#include "plugin/expert.h"

#include <filesystem>
#include <sstream>

namespace omnid {
namespace {

struct ErrorBuffer {
  char text[2048] = {0};
  omnid_error err{text, sizeof(text)};
  std::string str() const { return text[0] ? std::string(text) : std::string("(no message)"); }
};

std::vector<std::string> SplitCameras(const char* s) {
  std::vector<std::string> out;
  if (s == nullptr) return out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ',')) {
    if (!item.empty()) out.push_back(item);
  }
  return out;
}

}  // namespace

Status CopyInputSpecs(const omnid_input_spec* specs, int32_t n, std::vector<InputSpec>* out) {
  if (n < 0 || (n > 0 && specs == nullptr)) return Internal("input specs missing");
  for (int32_t i = 0; i < n; ++i) {
    const omnid_input_spec& s = specs[i];
    InputSpec in;
    in.kind = static_cast<omnid_input_kind>(s.kind);
    in.name = s.name ? s.name : "";
    in.cameras = SplitCameras(s.camera);
    in.height = s.height;
    in.width = s.width;
    in.length = s.length;
    in.num_points = s.num_points;
    for (int k = 0; k < 3; ++k) {
      in.bounds_min[k] = s.bounds_min[k];
      in.bounds_max[k] = s.bounds_max[k];
    }
    const std::string where = "input " + std::to_string(i) + " ('" + in.name + "')";
    if (in.name.empty()) return Internal(where + ": no name");
    switch (in.kind) {
      case OMNID_INPUT_RGB:
      case OMNID_INPUT_DEPTH:
      case OMNID_INPUT_CAMERA:
        if (in.cameras.size() != 1) return Internal(where + ": needs exactly one camera");
        if (in.height <= 0 || in.width <= 0) return Internal(where + ": needs an image size");
        break;
      case OMNID_INPUT_POINTCLOUD:
        if (in.cameras.empty()) return Internal(where + ": needs at least one camera");
        if (in.num_points <= 0) return Internal(where + ": needs num_points");
        break;
      case OMNID_INPUT_PROPRIO:
      case OMNID_INPUT_EXTRA:
        if (in.length <= 0) return Internal(where + ": needs a positive length");
        break;
      default:
        return Internal(where + ": unknown input kind " + std::to_string(s.kind));
    }
    out->push_back(std::move(in));
  }
  return Status::Ok();
}

Expert::~Expert() {
  if (instance_ != nullptr) api_->destroy(instance_);
}

Status Expert::Create(const std::string& name, std::shared_ptr<PluginLibrary> library,
                      const std::string& config_path, std::unique_ptr<Expert>* out) {
  const omnid_plugin& t = library->table();
  if (t.kind != OMNID_PLUGIN_EXPERT)
    return Internal("plugin " + library->path() + " is not an expert plugin");
  auto e = std::unique_ptr<Expert>(new Expert());
  e->name_ = name;
  e->plugin_name_ = t.name ? t.name : "";
  e->api_ = t.expert;
  e->thread_safe_ = t.thread_safe != 0;
  e->library_ = std::move(library);

  const std::string model_dir = std::filesystem::path(config_path).parent_path().string();
  omnid_create_args args{};
  args.config_path = config_path.c_str();
  args.model_dir = model_dir.c_str();
  ErrorBuffer eb;
  if (e->api_->create(&args, &e->instance_, &eb.err) != OMNID_OK || e->instance_ == nullptr) {
    e->instance_ = nullptr;
    return Internal("expert '" + name + "': plugin " + e->library_->path() +
                    " failed to create: " + eb.str());
  }
  omnid_expert_info info{};
  if (e->api_->describe(e->instance_, &info, &eb.err) != OMNID_OK)
    return Internal("expert '" + name + "': describe failed: " + eb.str());
  ExpertSpec& s = e->spec_;
  s.modality = info.modality ? info.modality : "";
  s.action_dim = info.action_dim;
  s.horizon = info.horizon;
  s.n_obs_steps = info.n_obs_steps;
  s.n_action_steps = info.n_action_steps;
  s.dt = info.dt;
  s.cond_dim = info.cond_dim;
  s.schedule = info.schedule;
  if (s.action_dim <= 0 || s.horizon <= 0 || s.n_obs_steps <= 0 || s.cond_dim < 0)
    return Internal("expert '" + name + "': describe gave a non-positive action_dim, horizon "
                    "or n_obs_steps");
  if (s.n_action_steps <= 0 || s.n_action_steps > s.horizon) s.n_action_steps = s.horizon;
  if (info.action_min != nullptr && info.action_max != nullptr) {
    s.action_min.assign(info.action_min, info.action_min + s.action_dim);
    s.action_max.assign(info.action_max, info.action_max + s.action_dim);
  }
  Status st = CopyInputSpecs(info.inputs, info.n_inputs, &s.inputs);
  if (!st.ok()) return Internal("expert '" + name + "': " + st.message());
  *out = std::move(e);
  return Status::Ok();
}

Status Expert::Encode(const omnid_observation_batch& obs, float* out_cond) {
  ErrorBuffer eb;
  omnid_status rc;
  if (thread_safe_) {
    rc = api_->encode(instance_, &obs, out_cond, &eb.err);
  } else {
    std::lock_guard<std::mutex> lock(mu_);
    rc = api_->encode(instance_, &obs, out_cond, &eb.err);
  }
  if (rc != OMNID_OK) return Internal("expert '" + name_ + "' encode failed: " + eb.str());
  return Status::Ok();
}

Status Expert::Predict(int64_t batch, const float* x_t, const int64_t* t, const float* cond,
                       float* out) {
  ErrorBuffer eb;
  omnid_status rc;
  if (thread_safe_) {
    rc = api_->predict(instance_, batch, x_t, t, cond, out, &eb.err);
  } else {
    std::lock_guard<std::mutex> lock(mu_);
    rc = api_->predict(instance_, batch, x_t, t, cond, out, &eb.err);
  }
  if (rc != OMNID_OK) return Internal("expert '" + name_ + "' predict failed: " + eb.str());
  return Status::Ok();
}

Gate::~Gate() {
  if (instance_ != nullptr) api_->destroy(instance_);
}

Status Gate::Create(const std::string& name, std::shared_ptr<PluginLibrary> library,
                    const std::string& config_path, const std::vector<const Expert*>& experts,
                    int n_obs_steps, std::unique_ptr<Gate>* out) {
  const omnid_plugin& t = library->table();
  if (t.kind != OMNID_PLUGIN_GATE)
    return Internal("plugin " + library->path() + " is not a gate plugin");
  auto g = std::unique_ptr<Gate>(new Gate());
  g->name_ = name;
  g->api_ = t.gate;
  g->thread_safe_ = t.thread_safe != 0;
  g->library_ = std::move(library);

  std::vector<const char*> names, modalities;
  std::vector<int32_t> dims;
  for (const Expert* e : experts) {
    names.push_back(e->name().c_str());
    modalities.push_back(e->spec().modality.c_str());
    dims.push_back(e->spec().cond_dim);
  }
  const std::string model_dir = std::filesystem::path(config_path).parent_path().string();
  omnid_create_args args{};
  args.config_path = config_path.c_str();
  args.model_dir = model_dir.c_str();
  args.n_experts = int32_t(experts.size());
  args.expert_names = names.data();
  args.expert_modalities = modalities.data();
  args.expert_cond_dims = dims.data();
  args.n_obs_steps = n_obs_steps;
  ErrorBuffer eb;
  if (g->api_->create(&args, &g->instance_, &eb.err) != OMNID_OK || g->instance_ == nullptr) {
    g->instance_ = nullptr;
    return Internal("gate '" + name + "': plugin " + g->library_->path() +
                    " failed to create: " + eb.str());
  }
  omnid_gate_info info{};
  if (g->api_->describe(g->instance_, &info, &eb.err) != OMNID_OK)
    return Internal("gate '" + name + "': describe failed: " + eb.str());
  g->needs_conditions_ = info.needs_conditions != 0;
  Status st = CopyInputSpecs(info.inputs, info.n_inputs, &g->inputs_);
  if (!st.ok()) return Internal("gate '" + name + "': " + st.message());
  *out = std::move(g);
  return Status::Ok();
}

Status Gate::Weights(const omnid_observation_batch& obs, const float* const* conds,
                     float* out_weights) {
  ErrorBuffer eb;
  omnid_status rc;
  if (thread_safe_) {
    rc = api_->weights(instance_, &obs, conds, out_weights, &eb.err);
  } else {
    std::lock_guard<std::mutex> lock(mu_);
    rc = api_->weights(instance_, &obs, conds, out_weights, &eb.err);
  }
  if (rc != OMNID_OK) return Internal("gate '" + name_ + "' failed: " + eb.str());
  return Status::Ok();
}

}  // namespace omnid
