#include "omnid/sim/server_source.h"

#include <chrono>
#include <cmath>
#include <cstring>
#include <map>
#include <memory>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>
#include <thread>

#include "omnid/v1/policy.pb.h"
#include "policy_client.h"

namespace omnid::sim {

bool ParseWeights(const std::string& text, std::map<std::string, double>* weights,
                  std::string* error) {
  weights->clear();
  if (text.empty()) return true;
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) {
    const auto eq = item.find('=');
    if (eq == std::string::npos || eq == 0) {
      *error = "--weights: expected name=weight, got '" + item + "'";
      return false;
    }
    const std::string name = item.substr(0, eq), value = item.substr(eq + 1);
    double w = 0;
    try {
      size_t used = 0;
      w = std::stod(value, &used);
      if (used != value.size()) throw std::invalid_argument(value);
    } catch (const std::exception&) {
      *error = "--weights: '" + value + "' for " + name + " is not a number";
      return false;
    }
    if (!std::isfinite(w)) {
      *error = "--weights: weight of " + name + " is not finite";
      return false;
    }
    if (!weights->emplace(name, w).second) {
      *error = "--weights: " + name + " given twice";
      return false;
    }
  }
  return true;
}

bool ParseSampler(const std::string& text, v1::Sampler* out, std::string* error) {
  out->Clear();
  if (text.empty()) return true;
  std::stringstream in(text);
  std::string item;
  std::getline(in, item, ':');
  if (item.empty()) {
    *error = "--sampler: expected KIND[:STEPS][:METHOD][:SIGMAS], got '" + text + "'";
    return false;
  }
  out->set_kind(item);
  while (std::getline(in, item, ':')) {
    if (item == "euler" || item == "heun") {
      out->set_method(item);
      continue;
    }
    try {
      size_t used = 0;
      if (item.find_first_of(",.") == std::string::npos) {
        const unsigned long steps = std::stoul(item, &used);
        if (used != item.size() || steps == 0 || steps > 100000) throw std::invalid_argument(item);
        out->set_steps(uint32_t(steps));
        continue;
      }
      std::stringstream ls(item);
      std::string v;
      while (std::getline(ls, v, ',')) {
        const float sigma = std::stof(v, &used);
        if (used != v.size() || !std::isfinite(sigma)) throw std::invalid_argument(v);
        out->add_sigmas(sigma);
      }
    } catch (const std::exception&) {
      *error = "--sampler: '" + item + "' in '" + text +
               "' is not a step count, euler/heun or a list of noise levels";
      return false;
    }
  }
  return true;
}

namespace {

std::string PngOf(const cv::Mat& m) {
  std::vector<uchar> buf;
  cv::imencode(".png", m, buf);
  return std::string(buf.begin(), buf.end());
}

}  // namespace

void FillObservationView(const CameraView& v, bool png, bool want_rgb, bool want_depth,
                         bool want_mask, v1::CameraView* out) {
  const int w = v.intrinsics.width, h = v.intrinsics.height;
  if (want_rgb && !v.rgb.empty()) {
    auto* img = out->mutable_rgb();
    img->set_width(uint32_t(w));
    img->set_height(uint32_t(h));
    if (png) {
      cv::Mat rgb(h, w, CV_8UC3, const_cast<uint8_t*>(v.rgb.data())), bgr;
      cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
      img->set_encoding(v1::IMAGE_ENCODING_PNG);
      img->set_data(PngOf(bgr));
    } else {
      img->set_encoding(v1::IMAGE_ENCODING_RGB8);
      img->set_data(std::string(reinterpret_cast<const char*>(v.rgb.data()), v.rgb.size()));
    }
  }
  if (want_depth && !v.depth.empty()) {
    auto* d = out->mutable_depth();
    d->set_width(uint32_t(w));
    d->set_height(uint32_t(h));
    if (png) {
      cv::Mat metres(h, w, CV_32FC1, const_cast<float*>(v.depth.data())), mm;
      metres.convertTo(mm, CV_16UC1, 1000.0, 0.5);
      d->set_encoding(v1::DEPTH_ENCODING_PNG16_MM);
      d->set_data(PngOf(mm));
    } else {
      d->set_encoding(v1::DEPTH_ENCODING_FLOAT32_M);
      d->set_data(std::string(reinterpret_cast<const char*>(v.depth.data()),
                              v.depth.size() * sizeof(float)));
    }
  }
  if (want_mask && !v.mask.empty()) {
    auto* m = out->mutable_mask();
    m->set_width(uint32_t(w));
    m->set_height(uint32_t(h));
    if (png) {
      cv::Mat labels(h, w, CV_8UC1, const_cast<uint8_t*>(v.mask.data()));
      m->set_encoding(v1::MASK_ENCODING_PNG);
      m->set_data(PngOf(labels));
    } else {
      m->set_encoding(v1::MASK_ENCODING_LABEL8);
      m->set_data(std::string(reinterpret_cast<const char*>(v.mask.data()), v.mask.size()));
    }
  }
  auto* k = out->mutable_intrinsics();
  k->set_fx(float(v.intrinsics.fx));
  k->set_fy(float(v.intrinsics.fy));
  k->set_cx(float(v.intrinsics.cx));
  k->set_cy(float(v.intrinsics.cy));
  for (double x : v.world_from_camera) out->add_extrinsics(float(x));
}

namespace {

class ServerSource final : public ActionSource {
 public:
  ServerSource(const ServerSourceOptions& o, const ServerPolicyFacts& facts, int worker)
      : options_(o),
        facts_(facts),
        client_(o.target, o.timeout_s, o.connection),
        robot_id_(o.robot_id + "-" + std::to_string(worker)) {}

  SourceNeeds needs() const override { return {facts_.needs_images, false, facts_.cameras}; }

  void reset(const EpisodeInfo& episode) override {
    if (session_) session_->Close();
    session_ = client_.OpenSession(robot_id_);
    episode_ = episode;
    episode_id_ = ServerEpisodeId(episode);
    last_sent_step_ = -1;
    answered_ = false;
  }

  ActionChunk next(std::span<const ObservationFrame> history) override {
    return next_real_time(history, RealTimeRequest{});
  }

  // With a server-side method the request carries the real-time fields: in the session form
  // (the server keeps the chunk it sent last) only the delay and the steps executed since its
  // observation; the prefix itself when this session has not been answered yet (a reconnect).
  ActionChunk next_real_time(std::span<const ObservationFrame> history,
                             const RealTimeRequest& rt) override {
    if (!session_) throw ActionSourceError("server source: next() before reset()");
    // A session that fails (its replica gone: UNAVAILABLE) is reopened, through the load
    // balancer to another replica, and the whole history re-sent, until reconnect_s has passed.
    const auto give_up = std::chrono::steady_clock::now() +
                         std::chrono::milliseconds(int64_t(options_.reconnect_s * 1000));
    for (;;) {
      v1::PredictResponse resp;
      int newest = -1;
      const grpc::Status s = Send(history, rt, &resp, &newest);
      if (s.ok()) return Chunk(resp, newest);
      const bool transient = s.error_code() == grpc::StatusCode::UNAVAILABLE ||
                             s.error_code() == grpc::StatusCode::CANCELLED;
      if (!transient || std::chrono::steady_clock::now() > give_up)
        throw ActionSourceError("omnid-server " + options_.target + ": " +
                                std::to_string(int(s.error_code())) + " " + s.error_message());
      ++reconnects_;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      session_ = client_.OpenSession(robot_id_);
      last_sent_step_ = -1;  // the new session has no history: send it all
      answered_ = false;     // ... and no last chunk: send the prefix itself
    }
  }

  // With observe_ahead, a frame the next request will read goes to the session at once (an
  // observe-only request, not waited for): the server prepares and encodes it while the robot
  // steps and renders the next one, and the request carries only its newest frame.
  // It carries the seed of the request that will read it, as the frame's point clouds are drawn
  // from the seed of the call that first prepares them: the chunks are those of a rollout
  // without observe_ahead.
  void observe_ahead(const ObservationFrame& frame, int request_step) override {
    if (!options_.observe_ahead || !session_ || frame.step <= last_sent_step_) return;
    v1::PredictRequest req;
    Header(&req);
    AddFrame(frame, &req);
    req.set_seed(RequestSeed(request_step));
    session_->Observe(std::move(req));
    last_sent_step_ = frame.step;  // a failure reopens the session, which re-sends the history
  }

  int reconnects() const { return reconnects_; }

 private:
  void AddRealTime(const RealTimeRequest& rt, v1::PredictRequest* req) const {
    if (rt.method.empty() || (rt.prefix.empty() && !answered_)) return;  // nothing runs before it
    v1::RealTime* r = req->mutable_real_time();
    r->set_method(rt.method);
    r->set_delay(uint32_t(rt.delay));
    r->set_schedule(rt.schedule);
    r->set_beta_max(float(rt.beta_max));
    if (rt.candidates > 0) req->mutable_sampler()->set_candidates(uint32_t(rt.candidates));
    if (answered_) {
      r->set_executed(uint32_t(rt.executed));
    } else {
      for (const Action& a : rt.prefix)
        for (float x : a) r->add_prefix(x);
    }
  }

  // Seeded from the episode and step, so a rollout is reproducible.
  uint64_t RequestSeed(int newest_step) const {
    return episode_.seed * 1000003ull + uint64_t(newest_step);
  }

  // What every request of this source names: policy, robot, episode, weights.
  void Header(v1::PredictRequest* req) const {
    req->set_policy(options_.policy);
    req->set_robot_id(robot_id_);
    req->set_episode_id(episode_id_);
    req->set_profile(options_.profile);
    req->set_experiment(options_.experiment);
    for (const auto& [name, w] : options_.weights) (*req->mutable_weights())[name] = float(w);
  }

  void AddFrame(const ObservationFrame& f, v1::PredictRequest* req) const {
    auto* o = req->add_observations();
    const auto p = f.Proprio();
    for (float x : p) o->add_proprio(x);
    o->set_timestamp(f.time);
    for (size_t c = 0; c < facts_.cameras.size(); ++c) {
      const CameraView* v = f.View(facts_.cameras[c]);
      if (v != nullptr)
        FillObservationView(*v, options_.image_encoding == "png", facts_.camera_rgb[c],
                            facts_.camera_depth[c], facts_.camera_mask[c],
                            &(*o->mutable_views())[facts_.cameras[c]]);
    }
  }

  grpc::Status Send(std::span<const ObservationFrame> history, const RealTimeRequest& rt,
                    v1::PredictResponse* resp, int* newest_out) {
    v1::PredictRequest req;
    Header(&req);
    if (!options_.sampler.empty()) {
      std::string error;
      if (!ParseSampler(options_.sampler, req.mutable_sampler(), &error))
        throw ActionSourceError(error);
    }
    // Only frames the server has not seen: its session holds the rest of the history.
    int newest = -1;
    for (const ObservationFrame& f : history) {
      if (f.step <= last_sent_step_ || f.step == newest) continue;
      newest = f.step;
      AddFrame(f, &req);
    }
    if (req.observations_size() == 0)
      throw ActionSourceError("server source: no new observation to send");
    req.set_seed(RequestSeed(newest));
    AddRealTime(rt, &req);
    *newest_out = newest;
    return session_->Predict(req, resp);
  }

  ActionChunk Chunk(const v1::PredictResponse& resp, int newest) {
    last_sent_step_ = newest;
    answered_ = true;
    if (options_.arm_log)
      options_.arm_log->Record(episode_.seed,
                               {robot_id_, episode_id_, resp.experiment(), resp.arm()});
    if (resp.action_dim() != uint32_t(kActionDim))
      throw ActionSourceError("policy '" + options_.policy + "' returns " +
                              std::to_string(resp.action_dim()) +
                              "-D actions; omnid-sim needs 4 (x, y, z, gripper)");
    ActionChunk chunk;
    chunk.n_action_steps = int(resp.n_action_steps());
    chunk.dt = resp.dt();
    for (const auto& [name, w] : resp.applied_weights()) chunk.weights[name] = w;
    for (uint32_t h = 0; h < resp.horizon(); ++h) {
      Action a;
      for (int k = 0; k < kActionDim; ++k) a[size_t(k)] = resp.actions(int(h) * kActionDim + k);
      chunk.actions.push_back(a);
    }
    return chunk;
  }

 private:
  ServerSourceOptions options_;
  ServerPolicyFacts facts_;
  client::PolicyClient client_;
  std::string robot_id_, episode_id_;
  EpisodeInfo episode_;
  std::unique_ptr<client::PolicySession> session_;
  int last_sent_step_ = -1;
  bool answered_ = false;  // this session has sent a chunk (the server holds it)
  int reconnects_ = 0;
};

// What the rollout loop needs of the policy: its history, chunk and the cameras to render.
ServerPolicyFacts FactsOf(const v1::PolicyDescription& d, const ServerSourceOptions& options) {
  ServerPolicyFacts facts;
  facts.n_obs_steps = int(std::max<uint32_t>(1, d.n_obs_steps()));
  facts.n_action_steps = int(d.n_action_steps());
  facts.dt = d.dt();
  // With fixed weights (--weights, or a --profile) only the experts with a non-zero weight run, so
  // only their cameras are rendered and sent; otherwise (the policy's defaults, a gate or an
  // experiment decide) every camera the policy reads.
  std::map<std::string, float> fixed;
  if (options.experiment.empty()) {
    if (!options.weights.empty()) {
      for (const auto& [name, w] : options.weights) fixed[name] = float(w);
    } else if (!options.profile.empty() && d.profiles().count(options.profile)) {
      for (const auto& [name, w] : d.profiles().at(options.profile).weights()) fixed[name] = w;
    }
  }
  auto add_camera = [&facts](const v1::CameraSpec& c) {
    for (size_t i = 0; i < facts.cameras.size(); ++i) {
      if (facts.cameras[i] == c.name()) {
        facts.camera_rgb[i] = facts.camera_rgb[i] || c.rgb();
        facts.camera_depth[i] = facts.camera_depth[i] || c.depth();
        facts.camera_mask[i] = facts.camera_mask[i] || c.mask();
        facts.camera_width[i] = std::max(facts.camera_width[i], int(c.width()));
        return;
      }
    }
    facts.cameras.push_back(c.name());
    facts.camera_rgb.push_back(c.rgb());
    facts.camera_depth.push_back(c.depth());
    facts.camera_mask.push_back(c.mask());
    facts.camera_width.push_back(int(c.width()));
  };
  if (fixed.empty()) {
    for (const auto& c : d.cameras()) add_camera(c);
  } else {
    for (const auto& e : d.experts()) {
      auto it = fixed.find(e.name());
      if (it == fixed.end() || it->second == 0.0f) continue;
      for (const auto& c : e.cameras()) add_camera(c);
    }
  }
  facts.needs_images = !facts.cameras.empty();
  for (bool m : facts.camera_mask) facts.needs_masks = facts.needs_masks || m;
  return facts;
}

}  // namespace

std::string ServerEpisodeId(const EpisodeInfo& e) {
  return e.task + "-" + e.variant + "-" + std::to_string(e.seed);
}

ActionSourceFactory MakeServerSourceFactory(const ServerSourceOptions& options, std::string* error,
                                            ServerPolicyFacts* facts_out) {
  if (options.image_encoding != "raw" && options.image_encoding != "png") {
    *error = "--image-encoding: expected raw or png, got '" + options.image_encoding + "'";
    return {};
  }
  client::PolicyClient probe(options.target, options.timeout_s, options.connection);
  if (!probe.WaitReady(std::min(options.timeout_s, 5.0))) {
    *error = "cannot reach omnid-server at " + options.target +
             (options.connection.tls()
                  ? std::string(" (TLS: check --ca, and --server-name if the certificate names "
                                "another host)")
                  : std::string(" (a server with TLS refuses a plaintext client: pass --ca "
                                "CA.pem; docs/hardening.md)"));
    return {};
  }
  v1::PolicyDescription d;
  if (grpc::Status s = probe.Describe(options.policy, &d); !s.ok()) {
    *error = "describe " + options.policy + " at " + options.target + ": " + s.error_message();
    return {};
  }
  if (d.action_dim() != uint32_t(kActionDim)) {
    *error = "policy '" + options.policy + "' has " + std::to_string(d.action_dim()) +
             "-D actions; omnid-sim needs 4 (x, y, z, gripper)";
    return {};
  }
  const ServerPolicyFacts facts = FactsOf(d, options);
  if (facts_out != nullptr) *facts_out = facts;
  return [options, facts](int worker) {
    return std::make_unique<ServerSource>(options, facts, worker);
  };
}

void AskedFor(const ServerPolicyFacts& facts, EnvConfig* env) {
  env->masks = env->masks || facts.needs_masks;
  for (size_t i = 0; i < facts.cameras.size(); ++i) {
    const int want = facts.camera_width[i];
    if (want > env->CameraSize(facts.cameras[i]).first) env->camera_sizes[facts.cameras[i]] = want;
  }
}

}  // namespace omnid::sim
