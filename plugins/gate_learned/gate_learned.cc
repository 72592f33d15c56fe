// `gate_learned`: soft gating over the experts' conditions (Multi-Modal Policy Consensus), trained
// by `python3 -m omnid_train.gate` (training/omnid_train/gate.py is the reference; docs/gates.md).
//
// Per row: f_i = the first `feature_dim_i` entries of expert i's condition (its observation
// features: dp_native appends a FiLM precompute after them), m_i = 1 if the server passed expert
// i's conditions, else 0 (its modality is missing).
//   z_i = m_i (f_i - input_mean_i) / input_std_i;  h = [z_1 .. z_E, m_1 .. m_E]
//   h = ReLU(W_k h + b_k) for the hidden layers;  logits = (W_L h + b_L) / temperature
//   w = softmax of the logits over {i : m_i = 1}, 0 for the others.
// No observation inputs; needs_conditions = 1; no mutable state, so thread-safe.
#include <yaml-cpp/yaml.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <map>
#include <string>
#include <vector>

#include "omnid_expert_yaml.hpp"
#include "omnid_plugin.hpp"
#include "omnid_safetensors.hpp"

namespace {

using Reader = omnid::sdk::YamlReader;
using RowMajor = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

struct Layer {
  RowMajor w;  // [out, in]
  Eigen::VectorXf b;
};

class LearnedGate final : public omnid::sdk::Gate {
 public:
  explicit LearnedGate(const omnid_create_args& args) {
    const Reader r(args.config_path);
    const YAML::Node cfg = r.load();
    r.allow(cfg, "",
            {"format", "plugin", "weights", "experts", "hidden", "temperature", "training"});
    std::string plugin;
    r.opt(cfg, "plugin", "", &plugin);
    if (plugin != "gate_learned") r.fail("plugin", "expected gate_learned");
    read_experts(r, cfg, args);
    temperature_ = 1.0f;
    r.opt(cfg, "temperature", "", &temperature_);
    if (!(temperature_ > 0)) r.fail("temperature", "expected a positive number");
    std::vector<int> hidden;
    r.opt(cfg, "hidden", "", &hidden);
    std::string weights = "weights.safetensors";
    r.opt(cfg, "weights", "", &weights);
    load_layers((std::filesystem::path(args.model_dir) / weights).string(), hidden);
    info_.n_inputs = 0;
    info_.inputs = nullptr;
    info_.needs_conditions = 1;
  }

  // gate expert k -> policy expert index; matched by name, so the policy may list them in any
  // order.
  void read_experts(const Reader& r, const YAML::Node& cfg, const omnid_create_args& args) {
    const std::string& file = r.file();
    const YAML::Node experts = cfg["experts"];
    if (!experts || !experts.IsSequence() || experts.size() == 0)
      r.fail("experts", "expected a list of {name, feature_dim}");
    const int E = int(experts.size());
    if (E != args.n_experts)
      throw std::runtime_error(file + ": the gate was trained for " + std::to_string(E) +
                               " experts, the policy has " + std::to_string(args.n_experts));
    std::map<std::string, int> policy_index;
    for (int i = 0; i < args.n_experts; ++i) policy_index[args.expert_names[i]] = i;
    for (int k = 0; k < E; ++k) {
      const YAML::Node e = experts[size_t(k)];
      const std::string at = "experts[" + std::to_string(k) + "]";
      if (!e.IsMap() || !e["name"] || !e["feature_dim"]) r.fail(at, "expected {name, feature_dim}");
      r.allow(e, at, {"name", "feature_dim", "modality"});
      std::string name, modality;
      int dim = 0;
      r.opt(e, "name", at, &name);
      r.opt(e, "feature_dim", at, &dim);
      r.opt(e, "modality", at, &modality);
      auto it = policy_index.find(name);
      if (it == policy_index.end()) {
        std::string have;
        for (int i = 0; i < args.n_experts; ++i)
          have += std::string(i ? ", " : "") + args.expert_names[i];
        throw std::runtime_error(file + ": expert '" + name +
                                 "' is not in the policy (its experts: " + have + ")");
      }
      const char* policy_modality =
          args.expert_modalities != nullptr ? args.expert_modalities[it->second] : nullptr;
      if (!modality.empty() && policy_modality != nullptr && modality != policy_modality)
        throw std::runtime_error(file + ": expert '" + name + "' was a " + modality +
                                 " expert in training, the policy's is " + policy_modality);
      const int cond_dim = args.expert_cond_dims[it->second];
      if (dim <= 0 || dim > cond_dim)
        throw std::runtime_error(file + ": expert '" + name + "': feature_dim " +
                                 std::to_string(dim) + " does not fit its condition of " +
                                 std::to_string(cond_dim) + " values");
      index_.push_back(it->second);
      dims_.push_back(dim);
      offsets_.push_back(total_);
      total_ += dim;
    }
    for (int k = 0; k < E; ++k) {
      if (std::count(index_.begin(), index_.end(), index_[size_t(k)]) != 1)
        throw std::runtime_error(file + ": expert '" + args.expert_names[index_[size_t(k)]] +
                                 "' is listed twice");
    }
    for (int i = 0; i < args.n_experts; ++i) cond_dims_.push_back(args.expert_cond_dims[i]);
  }

  // The input statistics and the MLP's layers, checked against the sizes gate.yaml implies.
  void load_layers(const std::string& wpath, const std::vector<int>& hidden) {
    const int E = int(index_.size());
    const auto st = omnid::sdk::SafetensorsFile::Read(wpath);
    auto tensor = [&](const std::string& name, std::vector<int64_t> shape) {
      const auto& e = st.entry(name);
      if (e.shape != shape) {
        auto str = [](const std::vector<int64_t>& s) {
          std::string r = "[";
          for (size_t i = 0; i < s.size(); ++i) r += (i ? ", " : "") + std::to_string(s[i]);
          return r + "]";
        };
        throw std::runtime_error(wpath + ": tensor '" + name + "' has shape " + str(e.shape) +
                                 ", gate.yaml implies " + str(shape));
      }
      return st.floats(name);
    };
    const auto mean = tensor("input_mean", {total_}), stdv = tensor("input_std", {total_});
    mean_ = Eigen::Map<const Eigen::VectorXf>(mean.data(), total_);
    std_ = Eigen::Map<const Eigen::VectorXf>(stdv.data(), total_);
    std::vector<int> sizes{int(total_) + E};
    sizes.insert(sizes.end(), hidden.begin(), hidden.end());
    sizes.push_back(E);
    for (size_t l = 0; l + 1 < sizes.size(); ++l) {
      const std::string p = "layers." + std::to_string(l) + ".";
      const auto w = tensor(p + "weight", {sizes[l + 1], sizes[l]});
      const auto b = tensor(p + "bias", {sizes[l + 1]});
      Layer layer;
      layer.w = Eigen::Map<const RowMajor>(w.data(), sizes[l + 1], sizes[l]);
      layer.b = Eigen::Map<const Eigen::VectorXf>(b.data(), sizes[l + 1]);
      layers_.push_back(std::move(layer));
    }
    if (st.contains("layers." + std::to_string(layers_.size()) + ".weight"))
      throw std::runtime_error(wpath + ": more layers than gate.yaml's hidden sizes " +
                               std::to_string(hidden.size()));
  }

  const omnid_gate_info& info() const override { return info_; }

  void weights(const omnid_observation_batch& obs, const float* const* conds, float* out) override {
    const int64_t B = obs.batch;
    const int E = int(dims_.size());
    if (B <= 0) return;
    if (conds == nullptr)
      throw omnid::sdk::InvalidArgument("gate_learned needs the experts' conditions");
    std::vector<float> mask(static_cast<size_t>(E));
    int present = 0;
    for (int k = 0; k < E; ++k) {
      mask[size_t(k)] = conds[index_[size_t(k)]] != nullptr ? 1.0f : 0.0f;
      present += conds[index_[size_t(k)]] != nullptr;
    }
    const int64_t P = int64_t(E);
    if (present == 0) {  // nothing to judge by: equal weights, the server renormalizes
      std::fill(out, out + B * P, 1.0f);
      return;
    }
    Eigen::MatrixXf h(total_ + E, B);  // one column per row
    for (int64_t b = 0; b < B; ++b) {
      for (int k = 0; k < E; ++k) {
        const int64_t off = offsets_[size_t(k)], d = dims_[size_t(k)];
        const float* c = conds[index_[size_t(k)]];
        if (c == nullptr) {
          h.col(b).segment(off, d).setZero();
        } else {
          const float* row = c + b * int64_t(cond_dims_at(k));
          for (int64_t j = 0; j < d; ++j) h(off + j, b) = (row[j] - mean_[off + j]) / std_[off + j];
        }
        h(total_ + k, b) = mask[size_t(k)];
      }
    }
    for (size_t l = 0; l < layers_.size(); ++l) {
      Eigen::MatrixXf next = layers_[l].w * h;
      next.colwise() += layers_[l].b;
      if (l + 1 < layers_.size()) next = next.cwiseMax(0.0f);
      h = std::move(next);
    }
    for (int64_t b = 0; b < B; ++b) {
      float mx = -std::numeric_limits<float>::infinity();
      for (int k = 0; k < E; ++k) {
        h(k, b) /= temperature_;
        if (mask[size_t(k)] > 0) mx = std::max(mx, h(k, b));
      }
      float sum = 0;
      std::vector<float> e(static_cast<size_t>(E), 0.0f);
      for (int k = 0; k < E; ++k) {
        if (mask[size_t(k)] > 0) {
          e[size_t(k)] = std::exp(h(k, b) - mx);
          sum += e[size_t(k)];
        }
      }
      for (int k = 0; k < E; ++k) out[b * P + index_[size_t(k)]] = e[size_t(k)] / sum;
    }
  }

 private:
  int64_t cond_dims_at(int k) const { return cond_dims_[size_t(index_[size_t(k)])]; }

  std::vector<int> index_;  // gate expert k -> policy expert
  std::vector<int64_t> dims_, offsets_;
  std::vector<int64_t> cond_dims_;  // per policy expert
  int64_t total_ = 0;
  float temperature_ = 1.0f;
  Eigen::VectorXf mean_, std_;
  std::vector<Layer> layers_;
  omnid_gate_info info_{};
};

}  // namespace

// Exports omnid_plugin_entry: kind gate, name "gate_learned", thread-safe (no mutable state).
OMNID_GATE_PLUGIN(LearnedGate, "gate_learned", "1.0.0", 1)
