// The `torchscript` expert: any PyTorch policy network saved as a TorchScript module, run with
// libtorch. The folder holds expert.yaml (format omnid-torchscript/1; the keys it shares with
// dp_native mean the same, docs/torchscript.md lists them) and the module, which has two methods:
//
//   encode(obs: Dict[str, Tensor]) -> Tensor      # obs[name]: the declared input, batch-first,
//                                                 # as the server prepares it; -> [B, cond_dim]
//   predict(x: Tensor, t: Tensor, cond: Tensor) -> Tensor
//       # x [B, horizon, action_dim] in the normalized action space; t [B]: int64 train
//       # timesteps (family ddpm) or float32 noise levels (sigma for edm / consistency, time for
//       # flow); -> the family's model output, [B, horizon, action_dim]
//
// With `frame_dim` > 0 in expert.yaml (an encoder that works per frame) it also has
//
//   encode_frame(obs: Dict[str, Tensor]) -> Tensor  # obs[name] of one step, [B, 1, ...]; -> [B,
//   frame_dim] combine_frames(frames: Tensor) -> Tensor        # [B, n_obs_steps, frame_dim] -> [B,
//   cond_dim]
//
// and the server encodes each frame of a session once (ABI 1.1).
//
// `python3 -m omnid_train.export_torchscript` writes such a folder from an omnid_train expert and
// `python3 -m omnid_train.import_lerobot` from a LeRobot DiffusionPolicy checkpoint.
#include <ATen/Parallel.h>
#include <torch/csrc/autograd/autograd.h>
#include <torch/cuda.h>
#include <torch/script.h>

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "omnid_expert_yaml.hpp"
#include "omnid_plugin.hpp"

namespace omnid::torchscript {
namespace {

using omnid::sdk::InvalidArgument;
namespace fs = std::filesystem;

// libtorch's intra-op pool is one per process: the largest `threads` asked for wins.
void request_threads(int threads) {
  static std::mutex mu;
  static int current = 0;
  std::lock_guard<std::mutex> lock(mu);
  if (threads > current) {
    at::set_num_threads(threads);
    current = threads;
  }
}

// Parses `device:`; refuses one this libtorch build or machine cannot run.
torch::Device parse_device(const sdk::YamlReader& r, const std::string& name) {
  std::optional<torch::Device> dev;
  try {
    dev.emplace(name);
  } catch (const c10::Error&) {
    r.fail("device", "'" + name + "' is not cpu or cuda:N");
  }
  if (dev->is_cpu()) return *dev;
  if (!dev->is_cuda()) r.fail("device", "'" + name + "': only cpu and cuda:N are supported");
  if (!at::hasCUDA())
    r.fail("device", "'" + name +
                         "': this libtorch build has no CUDA (Debian's libtorch is CPU-only); "
                         "use device: cpu or build omnid against a CUDA libtorch");
  const int64_t n = int64_t(torch::cuda::device_count());
  const int64_t index = dev->has_index() ? dev->index() : 0;
  if (index >= n)
    r.fail("device", "'" + name + "': " + std::to_string(n) + " CUDA device(s) visible");
  return torch::Device(torch::kCUDA, c10::DeviceIndex(index));
}

// Runs fn, turning libtorch's errors (which carry a C++ backtrace) into their message alone.
template <typename Fn>
auto torch_call(const std::string& what, Fn&& fn) {
  try {
    return fn();
  } catch (const c10::Error& e) {
    throw std::runtime_error(what + ": " + e.what_without_backtrace());
  }
}

std::string shape_str(at::IntArrayRef shape) {
  std::string s = "[";
  for (size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  return s + "]";
}

// The keys an expert.yaml of this plugin may hold.
void CheckKeys(const sdk::YamlReader& r, const YAML::Node& y) {
  // source, cameras, proprio_keys and observation_mapping document the folder
  // (export_torchscript.py, import_lerobot.py).
  r.allow(y, "", {"format",         "plugin",
                  "module",         "device",
                  "threads",        "modality",
                  "cameras",        "proprio_keys",
                  "inputs",         "cond_dim",
                  "frame_dim",      "action_dim",
                  "horizon",        "n_obs_steps",
                  "n_action_steps", "dt",
                  "schedule",       "family",
                  "family_params",  "normalization",
                  "source",         "observation_mapping"});
  r.allow(y["normalization"], "normalization", {"action"});
}

class TorchScriptExpert final : public sdk::Expert {
 public:
  explicit TorchScriptExpert(const omnid_create_args& args) {
    const sdk::YamlReader r(args.config_path);
    const YAML::Node y = r.load();
    CheckKeys(r, y);
    std::string format;
    r.opt(y, "format", "", &format);
    if (format != "omnid-torchscript/1")
      r.fail("format", "'" + format + "' is not omnid-torchscript/1");
    const std::string dir = args.model_dir != nullptr && *args.model_dir != '\0'
                                ? std::string(args.model_dir)
                                : fs::path(args.config_path).parent_path().string();
    modality_ = r.req<std::string>(y, "modality");
    std::string module_file = "model.pt", device = "cpu";
    int threads = 0;
    r.opt(y, "module", "", &module_file);
    r.opt(y, "device", "", &device);
    r.opt(y, "threads", "", &threads);
    r.opt(y, "frame_dim", "", &info_.frame_dim);
    if (info_.frame_dim < 0) r.fail("frame_dim", "must be >= 0 (0: no per-frame encoding)");
    info_.action_dim = r.req<int32_t>(y, "action_dim");
    info_.horizon = r.req<int32_t>(y, "horizon");
    info_.n_obs_steps = r.req<int32_t>(y, "n_obs_steps");
    info_.n_action_steps = info_.horizon;
    r.opt(y, "n_action_steps", "", &info_.n_action_steps);
    info_.dt = 0.1f;
    r.opt(y, "dt", "", &info_.dt);
    info_.cond_dim = r.req<int32_t>(y, "cond_dim");
    r.positive("action_dim", info_.action_dim);
    r.positive("horizon", info_.horizon);
    r.positive("n_obs_steps", info_.n_obs_steps);
    r.positive("n_action_steps", info_.n_action_steps);
    r.positive("cond_dim", info_.cond_dim);
    if (info_.n_action_steps > info_.horizon)
      r.fail("n_action_steps", "exceeds horizon " + std::to_string(info_.horizon));
    if (threads < 0) r.fail("threads", "must be >= 0 (0: libtorch's default)");
    info_.schedule = sdk::read_schedule(r, y["schedule"]);
    omnid_family family{};
    sdk::read_family(r, y, &family, &info_.noise);
    info_.family = family;
    decls_ = sdk::read_inputs(r, y["inputs"]);
    specs_ = sdk::specs_of(decls_);
    info_.n_inputs = int32_t(specs_.size());
    info_.inputs = specs_.data();
    if (const YAML::Node norm = y["normalization"]; norm && norm["action"]) {
      action_ = r.minmax(norm["action"], "normalization.action", size_t(info_.action_dim));
      info_.action_min = action_.min.data(), info_.action_max = action_.max.data();
    }
    info_.modality = modality_.c_str();

    load_module(r, fs::path(dir) / module_file, device, threads);
  }

  // Loads the module on `device`, checks its methods and runs it once on zeros.
  void load_module(const sdk::YamlReader& r, const fs::path& path, const std::string& device,
                   int threads) {
    device_ = parse_device(r, device);
    if (threads > 0) request_threads(threads);
    if (!fs::exists(path)) r.fail("module", "'" + path.string() + "' does not exist");
    module_ = torch_call(path.string(), [&] { return torch::jit::load(path.string(), device_); });
    module_.eval();
    std::vector<const char*> methods{"encode", "predict"};
    if (info_.frame_dim > 0) methods.insert(methods.end(), {"encode_frame", "combine_frames"});
    for (const char* m : methods)
      if (!module_.find_method(m))
        r.fail("module", path.string() + " has no method '" + m + "' (docs/torchscript.md)");
    check_dry_run(r);
  }

  const omnid_expert_info& info() const override { return info_; }

  void encode(const omnid_observation_batch& obs, float* out_cond) override {
    c10::InferenceMode guard;
    const at::Tensor cond =
        run("encode", {inputs(obs, info_.n_obs_steps)}, {obs.batch, info_.cond_dim});
    std::memcpy(out_cond, cond.data_ptr<float>(), size_t(cond.numel()) * sizeof(float));
  }

  void encode_frame(const omnid_observation_batch& obs, float* out_frames) override {
    if (info_.frame_dim <= 0) throw sdk::Unsupported("encode_frame: expert.yaml has no frame_dim");
    c10::InferenceMode guard;
    const at::Tensor f = run("encode_frame", {inputs(obs, 1)}, {obs.batch, info_.frame_dim});
    std::memcpy(out_frames, f.data_ptr<float>(), size_t(f.numel()) * sizeof(float));
  }

  void combine_frames(int64_t batch, const float* frames, float* out_cond) override {
    if (info_.frame_dim <= 0)
      throw sdk::Unsupported("combine_frames: expert.yaml has no frame_dim");
    c10::InferenceMode guard;
    const at::Tensor in =
        from(frames, {batch, info_.n_obs_steps, info_.frame_dim}, torch::kFloat32);
    const at::Tensor cond = run("combine_frames", {in}, {batch, info_.cond_dim});
    std::memcpy(out_cond, cond.data_ptr<float>(), size_t(cond.numel()) * sizeof(float));
  }

  void predict(int64_t batch, const float* x_t, const int64_t* t, const float* cond,
               float* out) override {
    if (info_.family != OMNID_FAMILY_DDPM)
      throw sdk::Unsupported("predict: this expert's family takes noise levels (predict_level)");
    c10::InferenceMode guard;
    const at::Tensor levels = from(t, {batch}, torch::kInt64);
    denoise(batch, x_t, levels, cond, out);
  }

  void predict_level(int64_t batch, const float* x, const float* level, const float* cond,
                     float* out) override {
    if (info_.family == OMNID_FAMILY_DDPM)
      throw sdk::Unsupported("predict_level: this expert is of the ddpm family (predict)");
    c10::InferenceMode guard;
    denoise(batch, x, from(level, {batch}, torch::kFloat32), cond, out);
  }

  // ABI 1.4: the vector-Jacobian product of predict with respect to x, by autograd through the
  // module (a traced module records its graph when its input requires grad).
  void vjp(int64_t batch, const float* x, const float* level, const float* cond,
           const float* cotangent, float* out_grad) override {
    const int64_t h = info_.horizon, a = info_.action_dim;
    torch::AutoGradMode grad_on(true);
    at::Tensor xin = from(x, {batch, h, a}, torch::kFloat32).requires_grad_(true);
    const at::Tensor levels = info_.family == OMNID_FAMILY_DDPM
                                  ? from(level, {batch}, torch::kFloat32).round().to(torch::kInt64)
                                  : from(level, {batch}, torch::kFloat32);
    const c10::IValue v = torch_call("predict", [&] {
      return module_.get_method("predict")(std::vector<c10::IValue>{
          xin, levels, from(cond, {batch, int64_t(info_.cond_dim)}, torch::kFloat32)});
    });
    if (!v.isTensor()) throw std::runtime_error("predict: the module returned no tensor");
    const at::Tensor y = v.toTensor();
    if (y.sizes() != at::IntArrayRef({batch, h, a}) || !y.requires_grad())
      throw std::runtime_error("vjp: predict's output does not depend on x through autograd");
    const at::Tensor cot = from(cotangent, {batch, h, a}, torch::kFloat32);
    const auto grads = torch_call("vjp", [&] { return torch::autograd::grad({y}, {xin}, {cot}); });
    const at::Tensor g = grads[0].to(torch::kCPU).contiguous();
    std::memcpy(out_grad, g.data_ptr<float>(), size_t(g.numel()) * sizeof(float));
  }

 private:
  // A server-owned buffer as a tensor on the expert's device (copied: the module may write).
  template <typename T>
  at::Tensor from(const T* data, std::vector<int64_t> shape, at::ScalarType type) const {
    at::Tensor t = torch::from_blob(const_cast<T*>(data), shape, torch::TensorOptions(type));
    return device_.is_cpu() ? t.clone() : t.to(device_);
  }

  // The declared inputs of `steps` observation steps, by name.
  c10::Dict<std::string, at::Tensor> inputs(const omnid_observation_batch& obs, int steps) const {
    c10::Dict<std::string, at::Tensor> out;
    for (const auto& d : decls_) out.insert(d.name, input_tensor(obs, d, steps));
    return out;
  }

  at::Tensor input_tensor(const omnid_observation_batch& obs, const sdk::InputDecl& d,
                          int steps) const {
    const omnid_tensor& t = sdk::input(obs, d.name);
    const bool rgb = d.spec.kind == OMNID_INPUT_RGB || d.spec.kind == OMNID_INPUT_MASK;  // u8
    if (t.dtype != (rgb ? OMNID_DTYPE_U8 : OMNID_DTYPE_F32))
      throw InvalidArgument("input '" + d.name + "': expected " + (rgb ? "u8" : "f32"));
    std::vector<int64_t> shape(t.shape, t.shape + t.ndim);
    if (t.ndim < 2 || shape[0] != obs.batch || shape[1] != steps)
      throw InvalidArgument("input '" + d.name + "': expected [batch, " + std::to_string(steps) +
                            ", ...]");
    return rgb ? from(static_cast<const uint8_t*>(t.data), shape, torch::kUInt8)
               : from(static_cast<const float*>(t.data), shape, torch::kFloat32);
  }

  void denoise(int64_t batch, const float* x, const at::Tensor& levels, const float* cond,
               float* out) {
    const int64_t h = info_.horizon, a = info_.action_dim;
    const at::Tensor y = run("predict",
                             {from(x, {batch, h, a}, torch::kFloat32), levels,
                              from(cond, {batch, int64_t(info_.cond_dim)}, torch::kFloat32)},
                             {batch, h, a});
    std::memcpy(out, y.data_ptr<float>(), size_t(y.numel()) * sizeof(float));
  }

  // Calls a method and checks that it returned a float tensor of `shape`; a CPU, contiguous one.
  at::Tensor run(const std::string& method, std::vector<c10::IValue> args,
                 const std::vector<int64_t>& shape) {
    const c10::IValue v = torch_call(method, [&] { return module_.get_method(method)(args); });
    if (!v.isTensor()) throw std::runtime_error(method + ": the module returned no tensor");
    at::Tensor t = v.toTensor();
    if (t.scalar_type() != torch::kFloat32 || t.sizes() != at::IntArrayRef(shape)) {
      throw std::runtime_error(method + ": the module returned " + shape_str(t.sizes()) + " " +
                               std::string(c10::toString(t.scalar_type())) + ", expected " +
                               shape_str(shape) + " Float (expert.yaml's sizes)");
    }
    return t.to(torch::kCPU).contiguous();
  }

  // Runs both methods once on a zero batch of one, so that a module that disagrees with
  // expert.yaml is refused at load, not at the first request.
  void check_dry_run(const sdk::YamlReader& r) {
    c10::InferenceMode guard;
    std::vector<omnid_tensor> tensors;
    std::vector<std::vector<uint8_t>> buffers;
    for (const auto& d : decls_) {
      omnid_tensor t{};
      t.name = d.name.c_str();
      const bool u8 = d.spec.kind == OMNID_INPUT_RGB || d.spec.kind == OMNID_INPUT_MASK;
      t.dtype = u8 ? OMNID_DTYPE_U8 : OMNID_DTYPE_F32;
      std::vector<int64_t> shape{1, info_.n_obs_steps};
      switch (d.spec.kind) {
        case OMNID_INPUT_RGB: shape.insert(shape.end(), {d.spec.height, d.spec.width, 3}); break;
        case OMNID_INPUT_DEPTH:
        case OMNID_INPUT_MASK: shape.insert(shape.end(), {d.spec.height, d.spec.width}); break;
        case OMNID_INPUT_POINTCLOUD: shape.insert(shape.end(), {d.spec.num_points, 3}); break;
        case OMNID_INPUT_CAMERA: shape.push_back(20); break;
        default: shape.push_back(d.spec.length);
      }
      t.ndim = int32_t(shape.size());
      int64_t n = t.dtype == OMNID_DTYPE_U8 ? 1 : 4;
      for (size_t i = 0; i < shape.size(); ++i) n *= (t.shape[i] = shape[i]);
      buffers.emplace_back(size_t(n), uint8_t{0});
      t.data = buffers.back().data();
      tensors.push_back(t);
    }
    omnid_observation_batch obs{};
    obs.batch = 1;
    obs.n_steps = info_.n_obs_steps;
    obs.n_inputs = int32_t(tensors.size());
    obs.inputs = tensors.data();
    std::vector<float> cond(size_t(info_.cond_dim)), x(size_t(info_.horizon * info_.action_dim)),
        y(x.size());
    try {
      encode(obs, cond.data());
      if (info_.frame_dim > 0) {
        // One frame of each input (the zero buffers hold n_obs_steps of them), then combined.
        for (auto& t : tensors) t.shape[1] = 1;
        obs.n_steps = 1;
        std::vector<float> frames(size_t(info_.n_obs_steps * info_.frame_dim));
        encode_frame(obs, frames.data());
        combine_frames(1, frames.data(), cond.data());
      }
      std::fill(cond.begin(), cond.end(), 0.0f);
      if (info_.family == OMNID_FAMILY_DDPM) {
        const int64_t t = 0;
        predict(1, x.data(), &t, cond.data(), y.data());
      } else {
        const float level = info_.family == OMNID_FAMILY_FLOW ? 0.5f : 1.0f;
        predict_level(1, x.data(), &level, cond.data(), y.data());
      }
    } catch (const std::exception& e) {
      r.fail("module", std::string("a dry run on zeros failed: ") + e.what());
    }
  }

  std::string modality_;
  std::vector<sdk::InputDecl> decls_;
  std::vector<omnid_input_spec> specs_;
  sdk::MinMax action_;
  omnid_expert_info info_{};
  torch::Device device_{torch::kCPU};
  torch::jit::Module module_;
};

}  // namespace
}  // namespace omnid::torchscript

OMNID_EXPERT_PLUGIN(omnid::torchscript::TorchScriptExpert, "torchscript", "1.0", 0)
