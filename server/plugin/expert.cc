#include "plugin/expert.h"

#include <cmath>
#include <filesystem>
#include <sstream>

namespace omnid {
namespace {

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

Status CheckSpec(const InputSpec& in, const std::string& where) {
  if (in.name.empty()) return Internal(where + ": no name");
  switch (in.kind) {
    case OMNID_INPUT_RGB:
    case OMNID_INPUT_DEPTH:
    case OMNID_INPUT_MASK:
    case OMNID_INPUT_CAMERA:
      if (in.cameras.size() != 1) return Internal(where + ": needs exactly one camera");
      if (in.height <= 0 || in.width <= 0) return Internal(where + ": needs an image size");
      return Status::Ok();
    case OMNID_INPUT_POINTCLOUD:
      if (in.cameras.empty()) return Internal(where + ": needs at least one camera");
      if (in.num_points <= 0) return Internal(where + ": needs num_points");
      return Status::Ok();
    case OMNID_INPUT_PROPRIO:
    case OMNID_INPUT_EXTRA:
      if (in.length <= 0) return Internal(where + ": needs a positive length");
      return Status::Ok();
  }
  return Internal(where + ": unknown input kind " + std::to_string(int(in.kind)));
}

Status CheckFamily(const ExpertSpec& s, bool has_predict, bool has_level, bool has_frames,
                   const std::string& who) {
  switch (s.family) {
    case OMNID_FAMILY_DDPM:
      if (!has_predict) return Internal(who + ": a ddpm expert must offer predict");
      break;
    case OMNID_FAMILY_EDM:
    case OMNID_FAMILY_CONSISTENCY:
      if (!(s.noise.sigma_min > 0 && s.noise.sigma_max > s.noise.sigma_min &&
            s.noise.sigma_data > 0 && s.noise.rho > 0))
        return Internal(who + ": describe gave invalid noise levels (sigma_min " +
                        std::to_string(s.noise.sigma_min) + ", sigma_max " +
                        std::to_string(s.noise.sigma_max) + ")");
      [[fallthrough]];
    case OMNID_FAMILY_FLOW:
      if (!has_level)
        return Internal(who + ": a " + std::string(FamilyName(s.family)) +
                        " expert must offer predict_level");
      break;
    default: return Internal(who + ": unknown family " + std::to_string(int(s.family)));
  }
  if (s.frame_dim < 0) return Internal(who + ": negative frame_dim");
  if (s.frame_dim > 0 && !has_frames)
    return Internal(who + ": frame_dim is set but encode_frame / combine_frames are missing");
  return Status::Ok();
}

}  // namespace

const char* FamilyName(omnid_family f) {
  switch (f) {
    case OMNID_FAMILY_DDPM: return "ddpm";
    case OMNID_FAMILY_EDM: return "edm";
    case OMNID_FAMILY_CONSISTENCY: return "consistency";
    case OMNID_FAMILY_FLOW: return "flow";
  }
  return "unknown";
}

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
      in.bounds_min[size_t(k)] = s.bounds_min[k];
      in.bounds_max[size_t(k)] = s.bounds_max[k];
    }
    if (Status st = CheckSpec(in, "input " + std::to_string(i) + " ('" + in.name + "')"); !st.ok())
      return st;
    out->push_back(std::move(in));
  }
  return Status::Ok();
}

Status Expert::Create(const std::string& name, std::shared_ptr<PluginLibrary> library,
                      const std::string& config_path, std::unique_ptr<Expert>* out) {
  const omnid_plugin& t = library->table();
  if (t.kind != OMNID_PLUGIN_EXPERT)
    return Internal("plugin " + library->path() + " is not an expert plugin");
  auto e = std::unique_ptr<Expert>(new Expert(name, library, t.expert->destroy));
  e->api_ = t.expert;
  e->has_minor1_ = t.abi_minor >= 1;
  // ABI 1.4 appended vjp: the table of an older plugin is shorter, so it is read only from 1.4 on.
  e->has_vjp_ = t.abi_minor >= 4 && t.expert->vjp != nullptr;
  const std::string model_dir = std::filesystem::path(config_path).parent_path().string();
  omnid_create_args args{};
  args.config_path = config_path.c_str();
  args.model_dir = model_dir.c_str();
  if (Status s = e->CreateInstance(e->api_->create, args, "expert"); !s.ok()) return s;
  omnid_expert_info info{};
  PluginError pe;
  if (e->api_->describe(e->instance_, &info, &pe.err) != OMNID_OK)
    return Internal("expert '" + name + "': describe failed: " + pe.str());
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
    return Internal("expert '" + name +
                    "': describe gave a non-positive action_dim, horizon "
                    "or n_obs_steps");
  if (s.n_action_steps <= 0 || s.n_action_steps > s.horizon) s.n_action_steps = s.horizon;
  if (info.action_min != nullptr && info.action_max != nullptr) {
    s.action_min.assign(info.action_min, info.action_min + s.action_dim);
    s.action_max.assign(info.action_max, info.action_max + s.action_dim);
  }
  bool has_level = false, has_frames = false;
  if (e->has_minor1_) {  // fields and calls appended in ABI 1.1
    s.family = static_cast<omnid_family>(info.family);
    s.noise = info.noise;
    s.frame_dim = info.frame_dim;
    has_level = e->api_->predict_level != nullptr;
    has_frames = e->api_->encode_frame != nullptr && e->api_->combine_frames != nullptr;
  }
  if (Status st = CheckFamily(s, e->api_->predict != nullptr, has_level, has_frames,
                              "expert '" + name + "'");
      !st.ok())
    return st;
  if (Status st = CopyInputSpecs(info.inputs, info.n_inputs, &s.inputs); !st.ok())
    return Internal("expert '" + name + "': " + st.message());
  *out = std::move(e);
  return Status::Ok();
}

Status Expert::Encode(const omnid_observation_batch& obs, float* out_cond) {
  return Call("encode",
              [&](void* i, omnid_error* err) { return api_->encode(i, &obs, out_cond, err); });
}

Status Expert::Predict(int64_t batch, const float* x_t, const int64_t* t, const float* cond,
                       float* out) {
  return Call("predict", [&](void* i, omnid_error* err) {
    return api_->predict(i, batch, x_t, t, cond, out, err);
  });
}

Status Expert::PredictLevel(int64_t batch, const float* x, const float* level, const float* cond,
                            float* out) {
  return Call("predict_level", [&](void* i, omnid_error* err) {
    return api_->predict_level(i, batch, x, level, cond, out, err);
  });
}

Status Expert::Vjp(int64_t batch, const float* x, const float* level, const float* cond,
                   const float* cotangent, float* out_grad) {
  if (!has_vjp_) return Internal("expert '" + name() + "' offers no vjp");
  Status s = Call("vjp", [&](void* i, omnid_error* err) {
    return api_->vjp(i, batch, x, level, cond, cotangent, out_grad, err);
  });
  if (!s.ok()) return s;
  const size_t n = size_t(batch) * size_t(spec_.horizon) * size_t(spec_.action_dim);
  for (size_t k = 0; k < n; ++k)
    if (!std::isfinite(out_grad[k]))
      return Internal("expert '" + name() + "' (plugin " + plugin_name() +
                      "): vjp returned a non-finite value");
  return Status::Ok();
}

Status Expert::EncodeFrame(const omnid_observation_batch& obs, float* out_frames) {
  return Call("encode_frame", [&](void* i, omnid_error* err) {
    return api_->encode_frame(i, &obs, out_frames, err);
  });
}

Status Expert::CombineFrames(int64_t batch, const float* frames, float* out_cond) {
  return Call("combine_frames", [&](void* i, omnid_error* err) {
    return api_->combine_frames(i, batch, frames, out_cond, err);
  });
}

}  // namespace omnid
