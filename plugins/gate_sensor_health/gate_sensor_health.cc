// `gate_sensor_health`: a gate that measures each sensor's quality from the observation itself and
// lowers the weight of experts whose sensors are degraded, smoothly.
//
// Per camera and request (the newest observation of the history):
//   RGB:   exposure (mean intensity), clipped fraction (pixels at <= 5 or >= 250), contrast (std
//          of gray), sharpness (variance of the Laplacian), and frozen stream (the same frame as
//          the robot's previous request, `frozen_after` times in a row);
//   depth: valid-pixel fraction and noise (median |d - median3x3(d)| over valid pixels, metres).
// Each measure maps to a quality in [0, 1] through a linear ramp between a "bad" and a "good"
// threshold (gate.yaml); a sensor's quality is the minimum of its measures, an expert's weight is
// its base weight times the minimum (expert_quality: min, the default) or the mean (mean) quality
// of the sensors it reads. The server renormalizes.
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <list>
#include <map>
#include <mutex>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <unordered_map>
#include <vector>

#include "omnid_expert_yaml.hpp"
#include "omnid_plugin.hpp"

namespace {

// q = 0 at `bad`, 1 at `good`, linear between (either direction).
struct Ramp {
  double bad = 0, good = 1;
  double operator()(double v) const {
    if (good == bad) return v >= good ? 1.0 : 0.0;
    return std::clamp((v - bad) / (good - bad), 0.0, 1.0);
  }
};

using Reader = omnid::sdk::YamlReader;

Ramp ReadRamp(const Reader& r, const YAML::Node& n, const std::string& section,
              const std::string& key, Ramp fallback) {
  if (!n || !n.IsMap() || !n[key]) return fallback;
  const YAML::Node ramp = n[key];
  const std::string at = section + "." + key;
  if (!ramp.IsMap() || !ramp["bad"] || !ramp["good"]) r.fail(at, "needs {bad, good}");
  r.allow(ramp, at, {"bad", "good"});
  Ramp out;
  r.opt(ramp, "bad", at, &out.bad);
  r.opt(ramp, "good", at, &out.good);
  return out;
}

struct Thresholds {
  Ramp dark{0.03, 0.15}, bright{0.97, 0.85}, clipped{0.6, 0.2}, contrast{0.01, 0.03},
      sharpness{5, 50};
  Ramp depth_valid{0.3, 0.8}, depth_noise{0.01, 0.002};
  int frozen_after = 2;  // identical newest frames in a row before a stream counts as frozen
};

class SensorHealthGate final : public omnid::sdk::Gate {
 public:
  explicit SensorHealthGate(const omnid_create_args& args) {
    const Reader r(args.config_path);
    const YAML::Node cfg = r.load();
    r.allow(cfg, "",
            {"plugin", "cameras", "image_size", "rgb", "depth", "frozen_after", "max_streams",
             "stream_idle_s", "use_depth", "expert_quality", "experts", "base_weights"});
    if (!cfg["cameras"] || !cfg["cameras"].IsSequence())
      r.fail("cameras", "expected a list of camera names");
    r.opt(cfg, "cameras", "", &cameras_);
    std::vector<int> size{84, 84};
    r.opt(cfg, "image_size", "", &size);
    if (size.size() != 2) r.fail("image_size", "expected [height, width]");
    h_ = size[0], w_ = size[1];
    read_thresholds(r, cfg);
    // The server's bound on per-robot state (limits.max_sessions robots, limits.session_idle_s)
    // sets this gate's: one stream per robot and camera. gate.yaml may set a tighter one.
    if (args.max_robot_states > 0)
      max_streams_ =
          int(std::min<int64_t>(args.max_robot_states * int64_t(cameras_.size()), 1 << 30));
    if (args.robot_state_idle_s > 0) stream_idle_s_ = args.robot_state_idle_s;
    int max_streams = max_streams_;
    double idle_s = stream_idle_s_;
    r.opt(cfg, "max_streams", "", &max_streams);
    r.opt(cfg, "stream_idle_s", "", &idle_s);
    max_streams_ = std::min(max_streams_, std::max(1, max_streams));
    stream_idle_s_ = std::min(stream_idle_s_, idle_s);
    use_depth_ = true;
    r.opt(cfg, "use_depth", "", &use_depth_);
    std::string q = "min";
    r.opt(cfg, "expert_quality", "", &q);
    if (q != "min" && q != "mean")
      r.fail("expert_quality", "expected min or mean, got '" + q + "'");
    mean_quality_ = q == "mean";
    read_experts(r, cfg, args);
    declare_inputs();
  }

  void read_thresholds(const Reader& r, const YAML::Node& cfg) {
    const YAML::Node rgb = cfg["rgb"], depth = cfg["depth"];
    r.allow(rgb, "rgb", {"dark", "bright", "clipped", "contrast", "sharpness"});
    r.allow(depth, "depth", {"valid", "noise"});
    t_.dark = ReadRamp(r, rgb, "rgb", "dark", t_.dark);
    t_.bright = ReadRamp(r, rgb, "rgb", "bright", t_.bright);
    t_.clipped = ReadRamp(r, rgb, "rgb", "clipped", t_.clipped);
    t_.contrast = ReadRamp(r, rgb, "rgb", "contrast", t_.contrast);
    t_.sharpness = ReadRamp(r, rgb, "rgb", "sharpness", t_.sharpness);
    t_.depth_valid = ReadRamp(r, depth, "depth", "valid", t_.depth_valid);
    t_.depth_noise = ReadRamp(r, depth, "depth", "noise", t_.depth_noise);
    r.opt(cfg, "frozen_after", "", &t_.frozen_after);
  }

  void read_experts(const Reader& r, const YAML::Node& cfg, const omnid_create_args& args) {
    const std::string& file = r.file();
    // Which sensors each expert reads: from `experts` in gate.yaml, else from its modality.
    const YAML::Node map = cfg["experts"];
    for (int e = 0; e < args.n_experts; ++e) {
      const std::string name = args.expert_names[e], modality = args.expert_modalities[e];
      std::vector<std::string> sensors;
      if (map && map.IsMap() && map[name]) {
        r.opt(map, name, "experts", &sensors);
      } else if (modality == "rgb" || modality == "bev") {
        for (const auto& c : cameras_) sensors.push_back(c + ".rgb");
      } else if (modality == "depth" || modality == "pointcloud") {
        for (const auto& c : cameras_) sensors.push_back(c + ".depth");
      }
      for (const auto& s : sensors) {
        const auto dot = s.rfind('.');
        if (dot == std::string::npos ||
            std::find(cameras_.begin(), cameras_.end(), s.substr(0, dot)) == cameras_.end() ||
            (s.substr(dot + 1) != "rgb" && s.substr(dot + 1) != "depth"))
          throw std::runtime_error(file + ": expert '" + name + "' reads '" + s +
                                   "', not a <camera>.rgb or <camera>.depth of the gate's cameras");
      }
      expert_sensors_.push_back(sensors);
      float base = 1.0f;
      r.opt(cfg["base_weights"], name, "base_weights", &base);
      base_.push_back(base);
    }
  }

  // The gate asks only for the sensors some expert reads: a request need not carry a camera
  // stream no expert uses (the side camera's RGB, say) for the gate to run.
  void declare_inputs() {
    for (const auto& c : cameras_) {
      for (const char* kind : {".rgb", ".depth"}) {
        const std::string s = c + kind;
        if (kind == std::string(".depth") && !use_depth_) continue;
        bool read = false;
        for (const auto& sensors : expert_sensors_)
          read = read || std::find(sensors.begin(), sensors.end(), s) != sensors.end();
        if (!read) continue;
        names_.push_back(s);
        cams_.push_back(c);
        specs_.push_back({kind == std::string(".rgb") ? OMNID_INPUT_RGB : OMNID_INPUT_DEPTH,
                          nullptr,
                          nullptr,
                          h_,
                          w_,
                          0,
                          0,
                          {0, 0, 0},
                          {0, 0, 0}});
      }
    }
    for (size_t i = 0; i < specs_.size(); ++i) specs_[i].camera = cams_[i].c_str();
    for (size_t i = 0; i < specs_.size(); ++i) specs_[i].name = names_[i].c_str();
    info_.n_inputs = int32_t(specs_.size());
    info_.inputs = specs_.data();
    info_.needs_conditions = 0;
  }

  const omnid_gate_info& info() const override { return info_; }

  omnid_state_stats state_stats() override {
    std::lock_guard<std::mutex> lock(mu_);
    return {int64_t(lru_.size()), evicted_lru_, evicted_ttl_};
  }

  void weights(const omnid_observation_batch& obs, const float* const*, float* out) override {
    const int64_t B = obs.batch, T = obs.n_steps;
    const size_t E = base_.size();
    for (int64_t b = 0; b < B; ++b) {
      std::map<std::string, double> quality;
      for (size_t i = 0; i < names_.size(); ++i) {
        const omnid_tensor& t = omnid::sdk::input(obs, names_[i]);
        const int64_t frame = (b * T + (T - 1)) * int64_t(h_) * w_;
        if (specs_[i].kind == OMNID_INPUT_RGB) {
          const auto* px = static_cast<const uint8_t*>(t.data) + frame * 3;
          quality[names_[i]] = std::min(RgbQuality(px), Frozen(obs.robot_ids[b], cams_[i], px));
        } else {
          quality[names_[i]] = DepthQuality(static_cast<const float*>(t.data) + frame);
        }
      }
      double total = 0;
      for (size_t e = 0; e < E; ++e) {
        double q = 1.0, sum = 0;
        for (const auto& s : expert_sensors_[e]) {
          const double qs = quality.count(s) ? quality[s] : 1.0;
          q = std::min(q, qs);
          sum += qs;
        }
        if (mean_quality_ && !expert_sensors_[e].empty())
          q = sum / double(expert_sensors_[e].size());
        out[b * int64_t(E) + int64_t(e)] = float(base_[e] * q);
        total += out[b * int64_t(E) + int64_t(e)];
      }
      // Every sensor degraded: nothing is better than anything else, keep the base weights.
      if (total <= 1e-6) {
        for (size_t e = 0; e < E; ++e) out[b * int64_t(E) + int64_t(e)] = base_[e];
      }
    }
  }

 private:
  double RgbQuality(const uint8_t* px) const {
    cv::Mat rgb(h_, w_, CV_8UC3, const_cast<uint8_t*>(px)), gray, lap;
    cv::cvtColor(rgb, gray, cv::COLOR_RGB2GRAY);
    cv::Scalar mean, stddev;
    cv::meanStdDev(gray, mean, stddev);
    int clipped = 0;
    for (int i = 0; i < h_ * w_; ++i) {
      const uint8_t r = px[3 * i], g = px[3 * i + 1], bl = px[3 * i + 2];
      const uint8_t hi = std::max({r, g, bl});
      clipped += hi >= 250 || hi <= 5;  // a saturated channel, or black
    }
    cv::Laplacian(gray, lap, CV_64F);
    cv::Scalar lm, ls;
    cv::meanStdDev(lap, lm, ls);
    const double exposure = mean[0] / 255.0;
    return std::min({t_.dark(exposure), t_.bright(exposure),
                     t_.clipped(double(clipped) / (h_ * w_)), t_.contrast(stddev[0] / 255.0),
                     t_.sharpness(ls[0] * ls[0])});
  }

  double DepthQuality(const float* d) const {
    cv::Mat depth(h_, w_, CV_32FC1, const_cast<float*>(d)), med;
    cv::medianBlur(depth, med, 3);
    int valid = 0;
    std::vector<float> diffs;
    diffs.reserve(size_t(h_) * w_);
    for (int i = 0; i < h_ * w_; ++i) {
      if (!(d[i] > 0)) continue;
      ++valid;
      const float m = med.ptr<float>()[i];
      if (m > 0) diffs.push_back(std::abs(d[i] - m));
    }
    const double fraction = double(valid) / (h_ * w_);
    double noise = 1.0;
    if (!diffs.empty()) {
      std::nth_element(diffs.begin(), diffs.begin() + long(diffs.size() / 2), diffs.end());
      noise = diffs[diffs.size() / 2];
    }
    return std::min(t_.depth_valid(fraction), t_.depth_noise(noise));
  }

  // 0 once the robot's newest frame of this camera has repeated frozen_after times in a row.
  double Frozen(const char* robot, const std::string& cam, const uint8_t* px) {
    if (robot == nullptr || robot[0] == '\0' || t_.frozen_after <= 0) return 1.0;
    const uint64_t h = FrameHash(px, size_t(h_) * size_t(w_) * 3);
    std::lock_guard<std::mutex> lock(mu_);
    Stream& s = Touch(std::string(robot) + "/" + cam);
    s.repeats = s.seen && s.hash == h ? s.repeats + 1 : 0;
    s.hash = h;
    s.seen = true;
    return s.repeats >= t_.frozen_after ? 0.0 : 1.0;
  }

  // FNV-1a over 8-byte words (then the tail bytes): a byte at a time the hash's multiply chain
  // cost a tenth of a millisecond per request for three 84 x 84 views.
  static uint64_t FrameHash(const uint8_t* px, size_t n) {
    uint64_t h = 14695981039346656037ull;
    size_t i = 0;
    for (; i + 8 <= n; i += 8) {
      uint64_t word;
      std::memcpy(&word, px + i, 8);
      h = (h ^ word) * 1099511628211ull;
    }
    for (; i < n; ++i) h = (h ^ px[i]) * 1099511628211ull;
    return h;
  }

  struct Stream {
    std::string key;
    bool seen = false;
    uint64_t hash = 0;
    int repeats = 0;
    std::chrono::steady_clock::time_point used;
  };

  // The stream of `key`, most recently used now. Bounded: past max_streams the least recently
  // used stream goes, and streams idle past stream_idle_s go (a robot that comes back starts a
  // new count, so at worst a frozen camera is noticed frozen_after requests later).
  Stream& Touch(const std::string& key) {
    const auto now = std::chrono::steady_clock::now();
    while (!lru_.empty()) {
      const bool full = lru_.size() >= size_t(max_streams_);
      const bool idle = now - lru_.back().used > std::chrono::duration<double>(stream_idle_s_);
      if ((!full && !idle) || lru_.back().key == key) break;
      ++(idle ? evicted_ttl_ : evicted_lru_);
      index_.erase(lru_.back().key);
      lru_.pop_back();
    }
    auto it = index_.find(key);
    if (it == index_.end()) {
      lru_.emplace_front();
      lru_.front().key = key;
      it = index_.emplace(key, lru_.begin()).first;
    } else {
      lru_.splice(lru_.begin(), lru_, it->second);
    }
    it->second->used = now;
    return *it->second;
  }

  std::vector<std::string> cameras_, names_, cams_;  // names_[i] = cams_[i] + ".rgb" | ".depth"
  int h_ = 84, w_ = 84;
  bool use_depth_ = true;
  bool mean_quality_ = false;  // expert_quality: mean (else min) over the sensors an expert reads
  Thresholds t_;
  std::vector<std::vector<std::string>> expert_sensors_;
  std::vector<float> base_;
  std::vector<omnid_input_spec> specs_;
  omnid_gate_info info_{};
  std::mutex mu_;
  int64_t evicted_lru_ = 0, evicted_ttl_ = 0;
  int max_streams_ = 4096;      // robot x camera streams remembered (server limits, gate.yaml)
  double stream_idle_s_ = 600;  // limits.session_idle_s, or gate.yaml stream_idle_s if smaller
  std::list<Stream> lru_;       // per robot and camera, most recently used first
  std::unordered_map<std::string, std::list<Stream>::iterator> index_;
};

}  // namespace

OMNID_GATE_PLUGIN(SensorHealthGate, "gate_sensor_health", "1.0.0", 1)
