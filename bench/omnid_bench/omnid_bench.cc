// omnid-bench: many simulated robots against one host, closed loop, with real camera frames.
//
// For each system (omnid with batching, omnid --no-batching, the PyTorch-eager gRPC server in
// bench/torch_policy_server.py), image encoding (raw RGB8 + float32 depth, PNG + PNG16 depth) and
// robot count R, it starts the server itself on loopback ports, runs R robot threads for a fixed
// time (each sends its next request when its chunk arrives, on its own StreamPredict session or
// unary calls), and measures chunks/s, client latency percentiles, mean rows per expert predict
// call (from /metrics deltas) and server CPU (from /proc/<pid>/stat deltas). Prints JSON; writes
// a PNG of throughput and p99 latency against R with --plot.
#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <random>
#include <regex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "cli.h"
#include "omnid/sim/env.h"
#include "omnid/sim/server_source.h"
#include "omnid/v1/policy.pb.h"
#include "policy_client.h"

namespace {

using json = nlohmann::json;
using Clock = std::chrono::steady_clock;
namespace fs = std::filesystem;
namespace v1 = omnid::v1;
namespace sim = omnid::sim;
namespace client = omnid::client;

#ifndef OMNID_BENCH_SOURCE_DIR
#define OMNID_BENCH_SOURCE_DIR "."
#endif

std::string ExeDir() {
  std::error_code ec;
  auto p = fs::read_symlink("/proc/self/exe", ec);
  return ec ? std::string(".") : p.parent_path().string();
}

std::string ReadFile(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

// ---------------------------------------------------------------------------------------------
// A child server: spawned with stdout+stderr on a pipe, ports read from its banner.

class ChildServer {
 public:
  ~ChildServer() { Stop(); }

  bool Start(const std::vector<std::string>& argv, const std::vector<std::string>& env_add,
             double timeout_s, std::string* error) {
    int fds[2];
    if (pipe(fds) != 0) return *error = "pipe failed", false;
    pid_ = fork();
    if (pid_ < 0) return *error = "fork failed", false;
    if (pid_ == 0) {
      dup2(fds[1], 1);
      dup2(fds[1], 2);
      close(fds[0]);
      close(fds[1]);
      sigset_t none;
      sigemptyset(&none);
      sigprocmask(SIG_SETMASK, &none, nullptr);
      for (const auto& e : env_add) putenv(const_cast<char*>(e.c_str()));
      std::vector<char*> args;
      for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
      args.push_back(nullptr);
      execv(args[0], args.data());
      std::fprintf(stderr, "exec %s failed: %s\n", args[0], std::strerror(errno));
      _exit(127);
    }
    close(fds[1]);
    fd_ = fds[0];
    reader_ = std::thread([this] { Read(); });
    const auto deadline = Clock::now() + std::chrono::duration<double>(timeout_s);
    std::unique_lock<std::mutex> lock(mu_);
    while (!serving_ && !eof_ && Clock::now() < deadline) cv_.wait_until(lock, deadline);
    if (!serving_) {
      *error = "server " + argv[0] + (eof_ ? " exited" : " did not start serving") + ":\n" + tail_;
      return false;
    }
    return true;
  }

  // Uses a server started elsewhere (its CPU is read from /proc/<pid> when pid > 0; never stopped).
  void Attach(const std::string& address, pid_t pid, int metrics_port) {
    address_ = address;
    pid_ = pid;
    metrics_port_ = metrics_port;
    attached_ = true;
  }

  void Stop() {
    if (attached_) return;
    if (pid_ > 0) {
      kill(pid_, SIGTERM);
      int status = 0;
      for (int i = 0; i < 300; ++i) {  // up to 30 s for the drain
        if (waitpid(pid_, &status, WNOHANG) == pid_) {
          pid_ = -1;
          break;
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
      }
      if (pid_ > 0) {
        kill(pid_, SIGKILL);
        waitpid(pid_, &status, 0);
        pid_ = -1;
      }
    }
    if (reader_.joinable()) reader_.join();
    if (fd_ >= 0) close(fd_), fd_ = -1;
  }

  pid_t pid() const { return pid_; }
  std::string address() const { return address_; }
  int metrics_port() const { return metrics_port_; }

  // utime + stime of the process (all threads), seconds.
  double CpuSeconds() const {
    const std::string s = ReadFile("/proc/" + std::to_string(pid_) + "/stat");
    const auto rp = s.rfind(')');
    if (rp == std::string::npos) return 0;
    std::istringstream in(s.substr(rp + 2));
    std::string field;
    double utime = 0, stime = 0;
    // Fields after the name start at 3 (state); utime is 14, stime 15.
    for (int i = 3; i <= 15 && (in >> field); ++i) {
      if (i == 14) utime = std::stod(field);
      if (i == 15) stime = std::stod(field);
    }
    return (utime + stime) / double(sysconf(_SC_CLK_TCK));
  }
  // Peak resident memory of the server process so far (VmHWM), MiB.
  double PeakRssMib() const {
    std::istringstream in(ReadFile("/proc/" + std::to_string(pid_) + "/status"));
    for (std::string line; std::getline(in, line);)
      if (line.rfind("VmHWM:", 0) == 0) return std::stod(line.substr(6)) / 1024.0;
    return 0;
  }

 private:
  void Read() {
    static const std::regex listen_re(R"(listening on ([0-9.]+):([0-9]+))");
    static const std::regex metrics_re(R"(metrics on [0-9.]+:([0-9]+))");
    std::string buf;
    char chunk[4096];
    for (;;) {
      const ssize_t n = read(fd_, chunk, sizeof chunk);
      if (n <= 0) break;
      buf.append(chunk, size_t(n));
      size_t nl;
      while ((nl = buf.find('\n')) != std::string::npos) {
        const std::string line = buf.substr(0, nl);
        buf.erase(0, nl + 1);
        std::lock_guard<std::mutex> lock(mu_);
        tail_ += line + "\n";
        if (tail_.size() > 4000) tail_.erase(0, tail_.size() - 4000);
        std::smatch m;
        if (std::regex_search(line, m, listen_re)) address_ = m[1].str() + ":" + m[2].str();
        if (std::regex_search(line, m, metrics_re)) metrics_port_ = std::stoi(m[1].str());
        if (line.find(": serving") != std::string::npos) serving_ = true;
        cv_.notify_all();
      }
    }
    std::lock_guard<std::mutex> lock(mu_);
    eof_ = true;
    cv_.notify_all();
  }

  pid_t pid_ = -1;
  int fd_ = -1;
  std::thread reader_;
  std::mutex mu_;
  std::condition_variable cv_;
  bool serving_ = false, eof_ = false, attached_ = false;
  std::string tail_, address_;
  int metrics_port_ = -1;
};

// GET http://127.0.0.1:port/metrics with a plain socket.
std::string HttpGetMetrics(int port) {
  const int s = socket(AF_INET, SOCK_STREAM, 0);
  if (s < 0) return "";
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(uint16_t(port));
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  std::string out;
  if (connect(s, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0) {
    const std::string req = "GET /metrics HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n";
    if (write(s, req.data(), req.size()) == ssize_t(req.size())) {
      char buf[8192];
      ssize_t n;
      while ((n = read(s, buf, sizeof buf)) > 0) out.append(buf, size_t(n));
    }
  }
  close(s);
  return out;
}

// Sum/count pairs of the histograms the bench reads, keyed "family|key".
struct Scrape {
  std::map<std::string, double> values;
};

std::string Label(const std::string& line, const std::string& name) {
  const std::string k = name + "=\"";
  const auto p = line.find(k);
  if (p == std::string::npos) return "";
  const auto e = line.find('"', p + k.size());
  return line.substr(p + k.size(), e - p - k.size());
}

Scrape ParseMetrics(const std::string& text) {
  Scrape s;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    const auto sp = line.rfind(' ');
    if (sp == std::string::npos) continue;
    double v = 0;
    try {
      v = std::stod(line.substr(sp + 1));
    } catch (const std::exception&) {
      continue;
    }
    for (const char* suffix : {"_sum", "_count"}) {
      const std::string batch = std::string("omnid_expert_batch_size") + suffix + "{";
      const std::string lat = std::string("omnid_request_latency_seconds") + suffix + "{";
      if (line.rfind(batch, 0) == 0 && Label(line, "call") == "predict")
        s.values["batch|" + Label(line, "expert") + suffix] += v;
      if (line.rfind(batch, 0) == 0 && Label(line, "call") == "encode")
        s.values["encbatch|" + Label(line, "expert") + suffix] += v;
      if (line.rfind(lat, 0) == 0) s.values["phase|" + Label(line, "phase") + suffix] += v;
    }
  }
  return s;
}

// ---------------------------------------------------------------------------------------------
// Frames: real lift renderings, encoded once per encoding.

struct FrameSet {
  std::vector<v1::Observation> raw, png;
};

bool MakeFrames(const v1::PolicyDescription& d, int seeds, int frames, FrameSet* out,
                std::string* error) {
  sim::EnvConfig cfg;
  cfg.task = sim::TaskKind::kLift;
  cfg.cameras.clear();
  int width = 84, height = 84;
  for (const auto& c : d.cameras()) {
    cfg.cameras.push_back(c.name());
    if (c.width() > 0) width = int(c.width()), height = int(c.height());
    cfg.masks = cfg.masks || c.mask();
  }
  cfg.image_width = width;
  cfg.image_height = height;
  const bool images = !cfg.cameras.empty();
  if (!images) cfg.cameras = {"front"};
  auto env = sim::TabletopEnv::Create(cfg, error);
  if (!env) return false;
  const uint32_t proprio_dim = std::max<uint32_t>(d.proprio_dim(), 4);
  for (int s = 0; s < seeds; ++s) {
    env->Reset(uint64_t(1000 + s));
    std::mt19937 rng{uint32_t(s)};
    std::uniform_real_distribution<float> step(-0.01f, 0.01f);
    for (int f = 0; f < frames; ++f) {
      const sim::ObservationFrame frame = env->Observe(images);
      for (int e = 0; e < 2; ++e) {
        v1::Observation o;
        const auto p = frame.Proprio();
        for (uint32_t i = 0; i < proprio_dim; ++i) o.add_proprio(i < p.size() ? p[i] : 0.0f);
        o.set_timestamp(frame.time);
        for (const auto& c : d.cameras()) {
          const sim::CameraView* v = frame.View(c.name());
          if (v == nullptr) return *error = "the simulator has no camera '" + c.name() + "'", false;
          sim::FillObservationView(*v, e == 1, c.rgb(), c.depth(), c.mask(),
                                   &(*o.mutable_views())[c.name()]);
        }
        (e == 0 ? out->raw : out->png).push_back(std::move(o));
      }
      // Drift the gripper a little so consecutive frames differ, as in a rollout.
      sim::Action a{frame.eef_pos[0] + step(rng), frame.eef_pos[1] + step(rng),
                    frame.eef_pos[2] + step(rng), 1.0f};
      env->Step(a);
    }
  }
  return true;
}

// ---------------------------------------------------------------------------------------------
// One measured point.

struct PointResult {
  int64_t chunks = 0, errors = 0;
  int64_t misses = 0;  // paced: chunks later than their deadline, and DEADLINE_EXCEEDED calls
  double wall_s = 0;
  std::vector<double> latency_ms;
  std::string first_error;
};

struct RunSpec {
  std::string address, policy, sampler, mode;
  // "none", or METHOD[:D] (rtc, inpaint, bid; D default 4): after a robot's first chunk every
  // request carries real_time, as a robot executing its chunk while the next is inferred does
  // (StreamPredict: the session form; unary: the last chunk's rest as the prefix).
  std::string real_time = "none";
  int n_action_steps = 8, action_dim = 4;
  const std::vector<v1::Observation>* frames = nullptr;
  int robots = 1, n_obs_steps = 2;
  double warmup_s = 1, duration_s = 10, period_s = 0;
  double deadline_s = 0;  // paced: a chunk must arrive within this (0: no deadline)
  client::ConnectionOptions connection;
};

// The real_time of a request sent n_action_steps after the last chunk's observation.
void AddRealTime(const RunSpec& spec, const std::vector<float>& last, v1::PredictRequest* req) {
  const size_t colon = spec.real_time.find(':');
  v1::RealTime* rt = req->mutable_real_time();
  rt->set_method(spec.real_time.substr(0, colon));
  rt->set_delay(
      colon == std::string::npos ? 4u : uint32_t(std::stoul(spec.real_time.substr(colon + 1))));
  if (spec.mode == "stream") {
    rt->set_executed(uint32_t(spec.n_action_steps));
    return;
  }
  const size_t from = size_t(spec.n_action_steps) * size_t(spec.action_dim);
  for (size_t i = from; i < last.size(); ++i) rt->add_prefix(last[i]);
}

PointResult RunPoint(const RunSpec& spec) {
  const auto t_start = Clock::now();
  const auto t_measure = t_start + std::chrono::duration_cast<Clock::duration>(
                                       std::chrono::duration<double>(spec.warmup_s));
  const auto t_end = t_measure + std::chrono::duration_cast<Clock::duration>(
                                     std::chrono::duration<double>(spec.duration_s));
  std::mutex mu;
  PointResult total;
  std::vector<std::thread> threads;
  const auto& frames = *spec.frames;
  for (int r = 0; r < spec.robots; ++r) {
    threads.emplace_back([&, r] {
      client::PolicyClient client(spec.address, 30.0, spec.connection);
      std::unique_ptr<client::PolicySession> session;
      PointResult mine;
      size_t idx = size_t(r) * 7 % frames.size();
      uint64_t n = 0;
      bool fresh = true;        // a new session needs the whole history
      std::vector<float> last;  // the last chunk (unary real time: its rest is the prefix)
      // Paced robots start evenly staggered over one period: real control loops are not in phase.
      if (spec.period_s > 0)
        std::this_thread::sleep_for(
            std::chrono::duration<double>(spec.period_s * double(r) / double(spec.robots)));
      while (Clock::now() < t_end) {
        v1::PredictRequest req;
        req.set_policy(spec.policy);
        req.set_robot_id("bench-" + std::to_string(r));
        req.set_episode_id("bench-" + std::to_string(r) + "-0");
        req.set_seed(uint64_t(r) * 1000003ull + n);
        std::string sampler_error;
        if (!spec.sampler.empty())
          sim::ParseSampler(spec.sampler, req.mutable_sampler(), &sampler_error);
        const bool stream = spec.mode == "stream";
        if (!fresh && spec.real_time != "none") AddRealTime(spec, last, &req);
        const int send = (!stream || fresh) ? spec.n_obs_steps : 1;
        for (int k = send - 1; k >= 0; --k)
          *req.add_observations() = frames[(idx + frames.size() - size_t(k)) % frames.size()];
        v1::PredictResponse resp;
        const auto t0 = Clock::now();
        grpc::Status s;
        if (stream) {
          if (!session) session = client.OpenSession("bench-" + std::to_string(r));
          s = session->Predict(req, &resp);
        } else {
          s = client.Predict(req, &resp, spec.deadline_s > 0 ? spec.deadline_s : 30.0);
        }
        const auto t1 = Clock::now();
        // A chunk counts when it arrives inside the measured window (so a system slower than the
        // window still gets a throughput); its latency is the whole call's.
        const bool measured = t1 >= t_measure && t1 <= t_end;
        const double ms = std::chrono::duration<double, std::milli>(t1 - t0).count();
        if (measured && spec.deadline_s > 0 &&
            ((s.ok() && ms > spec.deadline_s * 1000) ||
             s.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED))
          ++mine.misses;
        if (s.ok()) {
          fresh = false;
          last.assign(resp.actions().begin(), resp.actions().end());
          if (measured) {
            ++mine.chunks;
            mine.latency_ms.push_back(ms);
          }
        } else {
          ++mine.errors;
          if (mine.first_error.empty())
            mine.first_error = std::to_string(int(s.error_code())) + " " + s.error_message();
          session.reset();
          fresh = true;
          std::this_thread::sleep_for(std::chrono::milliseconds(50));
        }
        ++n;
        idx = (idx + 1) % frames.size();
        if (spec.period_s > 0) {
          // Paced: the next observation is due one period after this request was sent (a late
          // chunk is followed at once, as a robot that ran out of actions would do).
          const auto next = t0 + std::chrono::duration_cast<Clock::duration>(
                                     std::chrono::duration<double>(spec.period_s));
          std::this_thread::sleep_until(std::min(next, t_end));
        }
      }
      if (session) session->Close();
      std::lock_guard<std::mutex> lock(mu);
      total.chunks += mine.chunks;
      total.errors += mine.errors;
      total.misses += mine.misses;
      total.latency_ms.insert(total.latency_ms.end(), mine.latency_ms.begin(),
                              mine.latency_ms.end());
      if (total.first_error.empty()) total.first_error = mine.first_error;
    });
  }
  for (auto& t : threads) t.join();
  total.wall_s = spec.duration_s;
  return total;
}

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const size_t rank = size_t(std::ceil(q * double(v.size())));
  return v[std::min(v.size() - 1, rank == 0 ? 0 : rank - 1)];
}

json Num(double x) {
  return std::isfinite(x) ? json(x) : json(nullptr);
}

// CPU seconds of this process (the robots' threads: request building, gRPC, protobuf).
double SelfCpuSeconds() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return double(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
         1e-6 * double(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

std::string Loadavg() {
  std::string s = ReadFile("/proc/loadavg");
  while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
  return s;
}

}  // namespace

int main(int argc, char** argv) {
  std::string config, policy, sampler, json_path, plot_path, server_bin, torch_server,
      python = "/usr/bin/python3", pythonpath;
  std::vector<int> robots = {1, 4, 16, 64};
  std::vector<std::string> systems = {"omnid", "nobatch", "torch"}, encodings = {"raw", "png"},
                           modes = {"stream"}, real_time = {"none"};
  double duration = 10, warmup = 1, period = 0, rate_hz = 10;
  int seeds = 4, frames = 8, max_batch = 0, torch_threads = 2;
  bool paced = false;
  std::string attach;
  int attach_pid = -1, attach_metrics = -1;
  client::ConnectionOptions conn;
  CLI::App app{
      "omnid-bench: many simulated robots against one host, closed loop, with real camera frames"};
  app.add_option("--config", config, "the server.yaml to serve (required unless --server)");
  app.add_option("--policy", policy, "policy to drive (default: the first the server lists)");
  app.add_option("--robots", robots, "robot counts (default 1,4,16,64)")->delimiter(',');
  app.add_option("--duration", duration,
                 "measured seconds per (system, encoding, R) point (default 10)");
  app.add_option("--warmup", warmup, "unmeasured seconds before each point (default 1)");
  app.add_option("--systems", systems, "of omnid,nobatch,torch (default all three)")
      ->delimiter(',');
  app.add_option("--encodings", encodings, "of raw,png (default raw,png)")->delimiter(',');
  app.add_option("--sampler", sampler,
                 "KIND[:STEPS][:euler|heun][:SIGMAS], e.g. ddim:10 (default: the policy's)");
  app.add_option("--mode", modes,
                 "stream (one StreamPredict session per robot, default), unary, or both "
                 "(stream,unary: side by side on the same server, with their CPU per chunk)")
      ->delimiter(',');
  app.add_option("--real-time", real_time,
                 "none (default), or METHOD[:D] of rtc, inpaint, bid (D default 4), several "
                 "comma-separated side by side: after its first chunk each robot's requests carry "
                 "the prefix; reports each method's CPU per chunk against none")
      ->delimiter(',');
  app.add_flag(
      "--paced", paced,
      "paced robots: each requests a chunk every n_action_steps / rate seconds, with that as "
      "its deadline; reports deadline misses");
  app.add_option("--rate-hz", rate_hz, "control rate of paced robots (default 10)");
  app.add_option(
      "--period", period,
      "paced robots with this period in seconds instead (0 = back to back, closed loop)");
  app.add_option("--seeds", seeds, "lift episodes rendered, cycled (default 4)");
  app.add_option("--frames", frames, "frames per episode (default 8)");
  app.add_option("--max-batch", max_batch, "passed to omnid-server");
  app.add_option("--json", json_path, "also write the JSON here");
  app.add_option("--plot", plot_path, "FILE.png: throughput and p99 latency against R");
  app.add_option("--server-bin", server_bin, "omnid-server (default: beside this binary)");
  app.add_option("--torch-server", torch_server,
                 "bench/torch_policy_server.py (default: from the source tree)");
  app.add_option("--python", python,
                 "interpreter for the PyTorch server and the plot (/usr/bin/python3)");
  app.add_option("--pythonpath", pythonpath,
                 "PYTHONPATH for it (default SRC/training:BUILD/python)");
  app.add_option("--torch-threads", torch_threads,
                 "torch.set_num_threads in the PyTorch server (default 2)");
  app.add_option("--server", attach,
                 "HOST:PORT: drive a server started elsewhere instead of starting one (system "
                 "omnid only; for load beside other clients)");
  app.add_option("--server-pid", attach_pid, "with --server: its pid, for its CPU per chunk");
  app.add_option("--server-metrics-port", attach_metrics,
                 "with --server: its metrics port, for batch sizes and phases");
  app.add_option("--ca", conn.ca_file, "TLS: the CA certificate to trust (PEM)");
  app.add_option("--cert", conn.cert_file, "mTLS: this client's certificate (PEM)");
  app.add_option("--key", conn.key_file, "mTLS: this client's private key (PEM)");
  app.add_option("--server-name", conn.server_name,
                 "TLS: the name to check the server's certificate against (default: the host)");
  app.add_option("--token", conn.token, "bearer token (or OMNID_TOKEN)")->envname("OMNID_TOKEN");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return omnid::cli::Exit(app, e, "omnid-bench");
  }
  if (paced && !(rate_hz > 0)) return std::cerr << "omnid-bench: --rate-hz must be positive\n", 2;
  if (config.empty() == attach.empty())
    return std::cerr << "omnid-bench: give --config (start a server) or --server (use one)\n", 2;
  for (const auto& s : systems)
    if (s != "omnid" && s != "nobatch" && s != "torch")
      return std::cerr << "omnid-bench: unknown system " << s << "\n", 2;
  for (const auto& e : encodings)
    if (e != "raw" && e != "png")
      return std::cerr << "omnid-bench: unknown encoding " << e << "\n", 2;
  for (const auto& m : modes)
    if (m != "stream" && m != "unary")
      return std::cerr << "omnid-bench: --mode stream|unary (or both, comma-separated)\n", 2;
  if (robots.empty() || *std::min_element(robots.begin(), robots.end()) < 1 || duration <= 0 ||
      warmup < 0 || seeds < 1 || frames < 1)
    return std::cerr << "omnid-bench: robots, duration, seeds and frames must be positive\n", 2;
  signal(SIGPIPE, SIG_IGN);

  const std::string exe_dir = ExeDir();
  if (server_bin.empty()) server_bin = exe_dir + "/omnid-server";
  if (torch_server.empty())
    torch_server = std::string(OMNID_BENCH_SOURCE_DIR) + "/bench/torch_policy_server.py";
  if (pythonpath.empty())
    pythonpath = std::string(OMNID_BENCH_SOURCE_DIR) +
                 "/training:" + fs::path(exe_dir + "/../python").lexically_normal().string();
  const std::string config_abs = config.empty() ? "" : fs::absolute(config).string();

  json out;
  out["machine"] = {{"cores", std::thread::hardware_concurrency()},
                    {"loadavg_start", Loadavg()},
                    {"cpu_pressure_start", ReadFile("/proc/pressure/cpu")}};
  out["config"] = config;
  out["mode"] = modes.size() == 1 ? json(modes[0]) : json(modes);
  out["period_s"] = period;
  out["paced"] = paced;
  out["rate_hz"] = paced ? rate_hz : 0.0;
  out["torch_threads"] = torch_threads;
  out["duration_s"] = duration;
  out["warmup_s"] = warmup;
  out["robots"] = robots;
  out["systems"] = systems;
  out["encodings"] = encodings;
  out["results"] = json::array();

  v1::PolicyDescription desc;
  FrameSet frame_set;
  bool have_frames = false;

  // Servers are stopped (SIGTERM, drain, exit) in the background while the next one starts.
  struct Joiner {
    std::vector<std::thread> threads;
    ~Joiner() {
      for (auto& t : threads)
        if (t.joinable()) t.join();
    }
  } stoppers;
  for (const std::string& system : systems) {
    auto server_ptr = std::make_unique<ChildServer>();
    ChildServer& server = *server_ptr;
    std::vector<std::string> args;
    std::vector<std::string> env;
    if (system == "torch") {
      args = {python,
              torch_server,
              "--config",
              config_abs,
              "--listen",
              "127.0.0.1:0",
              "--torch-threads",
              std::to_string(torch_threads),
              "--workers",
              std::to_string(std::max(8, *std::max_element(robots.begin(), robots.end()) + 4))};
      env = {"PYTHONPATH=" + pythonpath, "PYTHONUNBUFFERED=1"};
    } else {
      args = {server_bin,    "--config",         config_abs,   "--listen",
              "127.0.0.1:0", "--metrics-listen", "127.0.0.1:0"};
      if (system == "nobatch") args.push_back("--no-batching");
      if (max_batch > 0) args.insert(args.end(), {"--max-batch", std::to_string(max_batch)});
    }
    std::string error;
    if (!attach.empty()) {
      if (system != "omnid") continue;  // another system cannot be attached to
      server.Attach(attach, attach_pid, attach_metrics);
    } else {
      std::cerr << "omnid-bench: starting " << system << std::endl;
      if (!server.Start(args, env, 120, &error)) {
        std::cerr << "omnid-bench: " << error << "\n";
        return 1;
      }
    }
    client::PolicyClient probe(server.address(), 30, conn);
    if (!probe.WaitReady(30)) {
      std::cerr << "omnid-bench: " << system << " at " << server.address() << " not ready\n";
      return 1;
    }
    if (policy.empty()) {
      std::vector<std::string> names;
      if (grpc::Status s = probe.ListPolicies(&names); !s.ok() || names.empty())
        return std::cerr << "omnid-bench: no policy to drive: " << s.error_message() << "\n", 1;
      policy = names[0];
    }
    if (!have_frames) {
      if (grpc::Status s = probe.Describe(policy, &desc); !s.ok())
        return std::cerr << "omnid-bench: describe " << policy << ": " << s.error_message() << "\n",
               1;
      if (!MakeFrames(desc, seeds, frames, &frame_set, &error))
        return std::cerr << "omnid-bench: rendering frames: " << error << "\n", 1;
      have_frames = true;
      out["policy"] = policy;
      out["sampler"] = sampler.empty() ? std::string("policy default") : sampler;
      json experts = json::array();
      for (const auto& e : desc.experts())
        experts.push_back({{"name", e.name()}, {"modality", e.modality()}, {"plugin", e.plugin()}});
      out["experts"] = experts;
      json cams = json::array();
      for (const auto& c : desc.cameras())
        cams.push_back({{"name", c.name()},
                        {"width", c.width()},
                        {"height", c.height()},
                        {"rgb", c.rgb()},
                        {"depth", c.depth()}});
      out["cameras"] = cams;
      out["frames"] = frame_set.raw.size();
      size_t raw_bytes = 0, png_bytes = 0;
      for (const auto& o : frame_set.raw) raw_bytes += o.ByteSizeLong();
      for (const auto& o : frame_set.png) png_bytes += o.ByteSizeLong();
      out["observation_bytes"] = {{"raw", raw_bytes / frame_set.raw.size()},
                                  {"png", png_bytes / frame_set.png.size()}};
    }
    for (const std::string& enc : encodings) {
      for (int r : robots) {
        for (const std::string& mode : modes) {
          for (const std::string& rt : real_time) {
            RunSpec spec;
            spec.real_time = rt;
            spec.n_action_steps = int(std::max<uint32_t>(1, desc.n_action_steps()));
            spec.action_dim = int(desc.action_dim());
            spec.address = server.address();
            spec.policy = policy;
            spec.sampler = sampler;
            spec.mode = mode;
            spec.frames = enc == "png" ? &frame_set.png : &frame_set.raw;
            spec.robots = r;
            spec.n_obs_steps = int(std::max<uint32_t>(1, desc.n_obs_steps()));
            spec.warmup_s = warmup;
            spec.duration_s = duration;
            spec.period_s = period;
            spec.connection = conn;
            if (paced) {  // a chunk every n_action_steps / rate seconds, due before the next one
              spec.period_s = double(std::max<uint32_t>(1, desc.n_action_steps())) / rate_hz;
              spec.deadline_s = spec.period_s;
            }
            // Deltas over the measured window only: sampled when warm-up ends and when it stops.
            Scrape before, after;
            double cpu0 = 0, cpu1 = 0, self0 = 0, self1 = 0;
            Clock::time_point w0, w1;
            std::atomic<bool> sampled{false};
            std::thread sampler_thread([&] {
              std::this_thread::sleep_for(std::chrono::duration<double>(warmup));
              if (server.metrics_port() > 0)
                before = ParseMetrics(HttpGetMetrics(server.metrics_port()));
              cpu0 = server.CpuSeconds();
              self0 = SelfCpuSeconds();
              w0 = Clock::now();
              std::this_thread::sleep_for(std::chrono::duration<double>(duration));
              cpu1 = server.CpuSeconds();
              self1 = SelfCpuSeconds();
              w1 = Clock::now();
              if (server.metrics_port() > 0)
                after = ParseMetrics(HttpGetMetrics(server.metrics_port()));
              sampled = true;
            });
            std::cerr << "omnid-bench: " << system << " " << enc << " " << mode
                      << (rt == "none" ? "" : " real_time " + rt) << " R=" << r << std::flush;
            PointResult pr = RunPoint(spec);
            sampler_thread.join();
            const double wall = std::chrono::duration<double>(w1 - w0).count();
            json res;
            res["system"] = system;
            res["mode"] = mode;
            res["real_time"] = rt;
            res["encoding"] = enc;
            res["robots"] = r;
            res["chunks"] = pr.chunks;
            res["errors"] = pr.errors;
            if (spec.deadline_s > 0) {
              res["deadline_s"] = spec.deadline_s;
              res["deadline_misses"] = pr.misses;
            }
            if (!pr.first_error.empty()) res["first_error"] = pr.first_error;
            res["chunks_per_s"] = double(pr.chunks) / duration;
            res["latency_ms"] = {{"p50", Num(Percentile(pr.latency_ms, 0.50))},
                                 {"p95", Num(Percentile(pr.latency_ms, 0.95))},
                                 {"p99", Num(Percentile(pr.latency_ms, 0.99))},
                                 {"max", Num(Percentile(pr.latency_ms, 1.0))}};
            const bool have_cpu = attach.empty() || attach_pid > 0;
            res["server_cpu_cores"] =
                wall > 0 && have_cpu ? Num((cpu1 - cpu0) / wall) : json(nullptr);
            res["server_cpu_ms_per_chunk"] =
                pr.chunks > 0 ? Num(1000.0 * (cpu1 - cpu0) * duration / wall / double(pr.chunks))
                              : json(nullptr);
            res["client_cpu_cores"] = wall > 0 ? Num((self1 - self0) / wall) : json(nullptr);
            if (system != "torch") res["server_peak_rss_mib"] = server.PeakRssMib();
            json batch = json::object(), enc_batch = json::object(), phases = json::object();
            double bsum = 0, bcount = 0;
            for (const auto& [key, v] : after.values) {
              if (key.size() < 6 || key.compare(key.size() - 4, 4, "_sum") != 0) continue;
              const std::string base = key.substr(0, key.size() - 4);
              const double ds = v - before.values[key];
              const double dc = after.values[base + "_count"] - before.values[base + "_count"];
              const auto bar = base.find('|');
              const std::string kind = base.substr(0, bar), name = base.substr(bar + 1);
              const json mean = dc > 0 ? json(ds / dc) : json(nullptr);
              if (kind == "batch")
                batch[name] = mean, bsum += ds, bcount += dc;
              else if (kind == "encbatch")
                enc_batch[name] = mean;
              else if (kind == "phase")
                phases[name] = dc > 0 ? json(1000.0 * ds / dc) : json(nullptr);
            }
            res["mean_batch_size"] = system == "torch" ? json(nullptr) : batch;
            res["mean_batch_size_all"] =
                system == "torch" || bcount == 0 ? json(nullptr) : json(bsum / bcount);
            res["mean_encode_batch_size"] = system == "torch" ? json(nullptr) : enc_batch;
            res["server_phase_ms"] = system == "torch" ? json(nullptr) : phases;
            std::cerr << ": " << res["chunks_per_s"].get<double>() << " chunks/s, p99 "
                      << res["latency_ms"]["p99"] << " ms, cpu " << res["server_cpu_cores"]
                      << std::endl;
            out["results"].push_back(res);
          }
        }
      }
    }
    stoppers.threads.emplace_back([s = std::move(server_ptr)] { s->Stop(); });
  }
  for (auto& t : stoppers.threads) t.join();

  // Ratios per (encoding, R).
  json ratios = json::array();
  auto find = [&](const std::string& sys, const std::string& enc, int r,
                  const std::string& mode = "", const std::string& rt = "") -> const json* {
    for (const auto& x : out["results"])
      if (x["system"] == sys && x["encoding"] == enc && x["robots"] == r &&
          (mode.empty() ? x["mode"] == modes[0] : x["mode"] == mode) &&
          x["real_time"] == (rt.empty() ? real_time[0] : rt))
        return &x;
    return nullptr;
  };
  for (const auto& enc : encodings)
    for (int r : robots) {
      const json* o = find("omnid", enc, r);
      if (o == nullptr) continue;
      json row = {{"encoding", enc}, {"robots", r}};
      for (const char* other : {"nobatch", "torch"}) {
        const json* b = find(other, enc, r);
        const std::string key = std::string("omnid_vs_") + other;
        const double ob = b ? (*b)["chunks_per_s"].get<double>() : 0;
        row[key] = (b && ob > 0) ? json((*o)["chunks_per_s"].get<double>() / ob) : json(nullptr);
      }
      const json* st = find("omnid", enc, r, "stream");
      const json* un = find("omnid", enc, r, "unary");
      if (st && un && (*st)["server_cpu_ms_per_chunk"].is_number() &&
          (*un)["server_cpu_ms_per_chunk"].is_number())
        row["stream_vs_unary_cpu_per_chunk"] = (*st)["server_cpu_ms_per_chunk"].get<double>() /
                                               (*un)["server_cpu_ms_per_chunk"].get<double>();
      const json* none = find("omnid", enc, r, "", "none");
      for (const std::string& rt : real_time) {
        const json* x = find("omnid", enc, r, "", rt);
        if (rt == "none" || !none || !x || !(*none)["server_cpu_ms_per_chunk"].is_number() ||
            !(*x)["server_cpu_ms_per_chunk"].is_number())
          continue;
        row["cpu_per_chunk_" + rt + "_vs_none"] = (*x)["server_cpu_ms_per_chunk"].get<double>() /
                                                  (*none)["server_cpu_ms_per_chunk"].get<double>();
        row["chunks_per_s_" + rt + "_vs_none"] =
            (*x)["chunks_per_s"].get<double>() / (*none)["chunks_per_s"].get<double>();
      }
      ratios.push_back(row);
    }
  out["ratios"] = ratios;
  out["machine"]["loadavg_end"] = Loadavg();
  out["machine"]["cpu_pressure_end"] = ReadFile("/proc/pressure/cpu");

  const std::string text = out.dump(2);
  if (!json_path.empty()) std::ofstream(json_path) << text << "\n";
  if (!plot_path.empty()) {
    const std::string tmp = json_path.empty() ? plot_path + ".json" : json_path;
    if (json_path.empty()) std::ofstream(tmp) << text << "\n";
    const std::string script =
        std::string(OMNID_BENCH_SOURCE_DIR) + "/bench/omnid_bench/plot_bench.py";
    const std::string cmd =
        "'" + python + "' '" + script + "' '" + tmp + "' '" + plot_path + "' 1>&2";
    if (std::system(cmd.c_str()) != 0)
      std::cerr << "omnid-bench: plotting failed (" << cmd << ")\n";
    else
      out["plot"] = plot_path;
    if (json_path.empty()) fs::remove(tmp);
  }
  std::cout << out.dump(2) << std::endl;
  return 0;
}
