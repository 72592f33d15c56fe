// omnid-bench-expert: latency of one expert plugin's encode and denoising step (predict) at
// several batch sizes, loaded through the server's own loader, and the FLOP rate reached as a
// fraction of an Eigen GEMM peak measured in the same run with the same compiler flags.
//
//   omnid-bench-expert --expert DIR [--batches 1,8,32,64] [--min-time 0.3] [--threads N]
//                      [--plugin PATH]   (default: libomnid_dp_native.so in ../plugins beside it)
//                      [--flops-from DIR]
//
// Prints one JSON object. FLOPs are counted from expert.yaml for dp_native experts (the GEMMs of
// every convolution and linear layer, as docs/training.md defines the network); for an expert of
// another plugin (a torchscript export, bench/torchscript_bench.py) from the dp_native folder it
// was exported from (--flops-from; `none` counts nothing, for a network dp_native does not have).
#include <dlfcn.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "expert_config.h"
#include "plugin/expert.h"
#include "plugin/plugin_library.h"

namespace {

using omnid::dp_native::ExpertConfig;
using Clock = std::chrono::steady_clock;

struct Timing {
  double min_ms = 0, median_ms = 0;
  int iters = 0;
};

template <typename Fn>
Timing measure(Fn&& fn, double min_time_s) {
  fn();  // warm-up
  std::vector<double> ms;
  const auto start = Clock::now();
  while (ms.size() < 5 ||
         (std::chrono::duration<double>(Clock::now() - start).count() < min_time_s &&
          ms.size() < 2000)) {
    const auto t0 = Clock::now();
    fn();
    ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
  }
  std::sort(ms.begin(), ms.end());
  return {ms.front(), ms[ms.size() / 2], int(ms.size())};
}

// FLOPs of one row (multiply-add = 2), counted per GEMM.
double conv1d(int in, int out, int k, int len) {
  return 2.0 * in * out * k * len;
}

double unet_flops(const ExpertConfig& c) {
  const auto& d = c.unet.down_dims;
  const int k = c.unet.kernel_size, levels = int(d.size());
  auto block = [&](int in, int out, int len) {
    return conv1d(in, out, k, len) + conv1d(out, out, k, len) +
           (in != out ? conv1d(in, out, 1, len) : 0);
  };
  double f = 0;
  int len = c.horizon, prev = c.action_dim;
  for (int i = 0; i < levels; ++i) {
    f += block(prev, d[size_t(i)], len) + block(d[size_t(i)], d[size_t(i)], len);
    prev = d[size_t(i)];
    if (i < levels - 1) {
      len /= 2;
      f += conv1d(prev, prev, 3, len);
    }
  }
  f += 2 * block(prev, prev, len);
  for (int j = 0; j < levels - 1; ++j) {
    const int out = d[size_t(levels - 2 - j)];
    f += block(2 * d[size_t(levels - 1 - j)], out, len) + block(out, out, len);
    f += conv1d(out, out, 4, len);  // ConvTranspose1d as one [4 out, in] x [in, len] GEMM
    len *= 2;
  }
  f += conv1d(d[0], d[0], k, c.horizon) + conv1d(d[0], c.action_dim, 1, c.horizon);
  return f;
}

// The diffusion transformer (docs/training.md, "Transformer backbone"): per token the embeddings,
// qkv, attention over the horizon, projection, MLP and head; per row the modulations.
double dit_flops(const ExpertConfig& c) {
  const double e = c.transformer.n_emb, h = c.horizon, a = c.action_dim;
  const double hidden = double(c.transformer.mlp_ratio) * e;
  const double block =
      h * (2 * e * 3 * e + 2 * 2 * h * e + 2 * e * e + 2 * 2 * e * hidden) + 2 * e * 6 * e;
  return h * 2 * a * e + c.transformer.n_layer * block + 2 * e * 2 * e + h * 2 * e * a;
}

double step_flops_of(const ExpertConfig& c) {
  return c.backbone == "transformer" ? dit_flops(c) : unet_flops(c);
}

int film_dim(const ExpertConfig& c) {
  if (c.backbone == "transformer") return c.transformer.n_emb;
  const auto& d = c.unet.down_dims;
  int n = 0;
  for (size_t i = 0; i < d.size(); ++i) n += 2 * d[i];
  n += 2 * d.back();
  for (size_t j = 0; j + 1 < d.size(); ++j) n += 2 * d[d.size() - 2 - j];
  return c.unet.cond_predict_scale ? 2 * n : n;
}

// The GroupNorm ResNet on an h x w input of cin channels; h, w become its output map's size.
double resnet_flops(const std::vector<int>& widths, int cin, int* h, int* w) {
  auto conv = [&](int in, int out, int k, int s) {
    const int ho = (*h + 2 * (k / 2) - k) / s + 1, wo = (*w + 2 * (k / 2) - k) / s + 1;
    return 2.0 * in * out * k * k * ho * wo;
  };
  double f = conv(cin, widths[0], 3, 2);
  *h = (*h - 1) / 2 + 1, *w = (*w - 1) / 2 + 1, cin = widths[0];
  for (size_t i = 0; i < widths.size(); ++i) {
    const int wd = widths[i], s = i == 0 ? 1 : 2;
    f += conv(cin, wd, 3, s);
    if (s != 1 || cin != wd) f += conv(cin, wd, 1, s);
    *h = (*h - 1) / s + 1, *w = (*w - 1) / s + 1;
    f += conv(wd, wd, 3, 1);
    cin = wd;
  }
  return f;
}

double encode_flops(const ExpertConfig& c, int obs_dim) {
  double step = 0;
  if (c.has_rgb()) {
    const auto& r = c.rgb;
    int h = r.crop_height, w = r.crop_width;
    double cam = resnet_flops(r.backbone_widths, 3 + r.mask_labels, &h, &w);
    const int cin = r.backbone_widths.back();
    if (r.hires_factor > 0) {  // the high-resolution path and its lateral conv, on its larger map
      h = r.hires_factor * r.crop_height, w = r.hires_factor * r.crop_width;
      cam += resnet_flops(r.hires_widths, 3, &h, &w) + 2.0 * r.hires_widths.back() * cin * h * w;
    }
    cam += 2.0 * cin * r.num_kp * h * w + 2.0 * 2 * r.num_kp * r.feature_dim;
    step += cam * double(c.cameras.size());
  }
  if (c.has_bev()) {
    // bev.py: the shared ResNet over every view, the value projection, then per OFG block the
    // offset/logit projections, the bilinear samples (4 taps x 2 FLOPs per channel), the output
    // projection and the FFN; then the reduction convolutions and the linear head.
    const auto& b = c.bev;
    const double views = double(c.cameras.size());
    int h = b.crop_height, w = b.crop_width, cin = 3;
    auto conv = [&](int in, int out, int k, int s) {
      const int ho = (h + 2 * (k / 2) - k) / s + 1, wo = (w + 2 * (k / 2) - k) / s + 1;
      return 2.0 * in * out * k * k * ho * wo;
    };
    double cam = conv(3, b.backbone_widths[0], 3, 2);
    h = (h - 1) / 2 + 1, w = (w - 1) / 2 + 1, cin = b.backbone_widths[0];
    for (size_t i = 0; i < b.backbone_widths.size(); ++i) {
      const int wd = b.backbone_widths[i], s = i == 0 ? 1 : 2;
      cam += conv(cin, wd, 3, s);
      if (s != 1 || cin != wd) cam += conv(cin, wd, 1, s);
      h = (h - 1) / s + 1, w = (w - 1) / s + 1;
      cam += conv(wd, wd, 3, 1);
      cin = wd;
    }
    cam += 2.0 * cin * b.value_dim * h * w;
    const double q = double(b.nx) * b.ny, d = b.query_dim;
    const double taps = double(b.heads) * views * b.anchors * b.points;
    double block = 2.0 * q * d * taps * 3 + q * taps * (b.value_dim / b.heads) * 8 +
                   2.0 * q * b.value_dim * d + 4.0 * q * d * b.ffn_dim;
    if (b.self_attention) block += 8.0 * q * d * d + 4.0 * q * q * d;
    double reduce = 0;
    int rh = b.ny, rw = b.nx, rc = b.query_dim;
    for (int ch : b.reduce_channels) {
      rh = (rh + 1) / 2, rw = (rw + 1) / 2;
      reduce += 2.0 * rc * ch * 9 * rh * rw;
      rc = ch;
    }
    step += cam * views + block * b.blocks + reduce + 2.0 * rc * rh * rw * b.feature_dim;
  }
  if (c.has_points()) {
    int cin = 3;
    for (int ch : c.pointcloud.channels) step += 2.0 * cin * ch * c.pointcloud.num_points, cin = ch;
    step += 2.0 * cin * c.pointcloud.feature_dim;
  }
  int cin = c.lowdim_dim();
  if (cin > 0)
    for (int m : c.lowdim.mlp_sizes) step += 2.0 * cin * m, cin = m;
  return step * c.n_obs_steps + 2.0 * obs_dim * film_dim(c);
}

// The GEMM peak module built with the same flags as the plugin library in use (gemm_peak.cc).
using GemmFn = double (*)(int m, int k, int n, int threads, double min_time_s);
GemmFn load_gemm(const std::string& isa) {
  const std::string path =
      std::string(OMNID_BENCH_GEMM_DIR) + "/libomnid_bench_gemm_" + isa + ".so";
  void* h = dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
  if (h == nullptr) {
    std::cerr << "cannot open " << path << ": " << dlerror() << "\n";
    std::exit(1);
  }
  return reinterpret_cast<GemmFn>(dlsym(h, "omnid_bench_gemm_gflops"));
}

std::vector<int> parse_list(const std::string& s) {
  std::vector<int> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ',')) out.push_back(std::stoi(item));
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  std::string dir;
  std::vector<int> batches{1, 8, 32, 64};
  double min_time = 0.3;
  std::string plugin, flops_dir;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::cerr << a << " needs a value\n";
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--expert")
      dir = next();
    else if (a == "--batches")
      batches = parse_list(next());
    else if (a == "--min-time")
      min_time = std::stod(next());
    else if (a == "--plugin")
      plugin = next();
    else if (a == "--flops-from")
      flops_dir = next();
    else if (a == "--threads")
      setenv("OMNID_DP_NATIVE_THREADS", next().c_str(), 1);
    else {
      std::cerr << "usage: omnid-bench-expert --expert DIR [--batches 1,8,32,64] [--min-time S] "
                   "[--threads N] [--plugin PATH] [--flops-from DIR]\n";
      return 2;
    }
  }
  if (dir.empty()) {
    std::cerr << "--expert DIR is required\n";
    return 2;
  }
  const std::string yaml = (std::filesystem::path(dir) / "expert.yaml").string();
  const std::string exe_dir = std::filesystem::canonical("/proc/self/exe").parent_path().string();
  omnid::Status s;
  if (plugin.empty()) s = omnid::FindPlugin("dp_native", {exe_dir + "/../plugins"}, &plugin);
  std::shared_ptr<omnid::PluginLibrary> lib;
  if (s.ok()) s = omnid::PluginLibrary::Open(plugin, &lib);
  std::unique_ptr<omnid::Expert> expert;
  if (s.ok()) s = omnid::Expert::Create("bench", lib, yaml, &expert);
  if (!s.ok()) {
    std::cerr << s.message() << "\n";
    return 1;
  }
  // The FLOP counts come from a dp_native expert.yaml: the expert's own, or (--flops-from) the
  // folder another plugin's expert was exported from.
  if (flops_dir.empty()) flops_dir = dir;
  // --flops-from none: no dp_native folder to count from (an imported network): FLOPs 0.
  const bool count = flops_dir != "none";
  ExpertConfig cfg;
  if (count)
    cfg =
        ExpertConfig::Load((std::filesystem::path(flops_dir) / "expert.yaml").string(), flops_dir);
  // The plugin's version names the ISA build the server got ("1.0.0+x86-64-v3").
  const std::string version = lib->table().version ? lib->table().version : "";
  const std::string isa =
      version.find('+') == std::string::npos ? "baseline" : version.substr(version.find('+') + 1);
  const GemmFn gemm_rate = load_gemm(isa);
  const auto& spec = expert->spec();
  // dp_native's condition carries the FiLM terms it precomputes; another plugin's is the
  // observation features alone.
  const int obs_dim = flops_dir == dir ? spec.cond_dim - film_dim(cfg) : spec.cond_dim;
  const double step_flops = count ? step_flops_of(cfg) : 0,
               enc_flops = count ? encode_flops(cfg, obs_dim) : 0;
  const char* env_threads = std::getenv("OMNID_DP_NATIVE_THREADS");
  const int threads = env_threads ? std::atoi(env_threads)
                                  : int(std::clamp(std::thread::hardware_concurrency(), 1u, 2u));

  // GEMM peak: a square product and one shaped like the U-Net's widest convolution at batch 64.
  const int wide = cfg.unet.down_dims.empty() ? 512 : cfg.unet.down_dims.back();
  // Measured before and after the expert's timings; the best of them is the peak (the machine
  // may be shared, so a single measurement can come out low).
  double peak1 = 0, peakn = 0;
  auto measure_peak = [&] {
    peak1 = std::max({peak1, gemm_rate(256, 256, 256, 1, min_time),
                      gemm_rate(wide, wide * cfg.unet.kernel_size, 64 * 4, 1, min_time)});
    peakn = std::max(peakn, threads > 1 ? gemm_rate(256, 256, 256, threads, min_time) : peak1);
  };
  measure_peak();

  std::mt19937 rng(1);
  struct Result {
    int64_t batch;
    int threads;
    Timing encode, step;
  };
  std::vector<Result> results;
  for (size_t bi = 0; bi < batches.size(); ++bi) {
    const int64_t b = batches[bi];
    std::vector<std::vector<uint8_t>> u8(spec.inputs.size());
    std::vector<std::vector<float>> f32(spec.inputs.size());
    std::vector<omnid_tensor> tensors;
    for (size_t i = 0; i < spec.inputs.size(); ++i) {
      const auto& in = spec.inputs[i];
      omnid_tensor t{};
      t.name = in.name.c_str();
      t.shape[0] = b;
      t.shape[1] = spec.n_obs_steps;
      const int64_t frames = b * spec.n_obs_steps;
      if (in.kind == OMNID_INPUT_RGB) {
        t.dtype = OMNID_DTYPE_U8, t.ndim = 5;
        t.shape[2] = in.height, t.shape[3] = in.width, t.shape[4] = 3;
        u8[i].resize(size_t(frames * in.height * in.width * 3));
        for (auto& v : u8[i]) v = uint8_t(rng() & 0xff);
        t.data = u8[i].data();
      } else if (in.kind == OMNID_INPUT_MASK) {  // labels 0..3: background and a few objects
        t.dtype = OMNID_DTYPE_U8, t.ndim = 4;
        t.shape[2] = in.height, t.shape[3] = in.width;
        u8[i].resize(size_t(frames * in.height * in.width));
        for (auto& v : u8[i]) v = uint8_t(rng() & 0x3);
        t.data = u8[i].data();
      } else if (in.kind == OMNID_INPUT_POINTCLOUD) {
        t.dtype = OMNID_DTYPE_F32, t.ndim = 4;
        t.shape[2] = in.num_points, t.shape[3] = 3;
        f32[i].resize(size_t(frames * in.num_points * 3));
        std::uniform_real_distribution<float> u(0, 1);
        for (size_t p = 0; p < f32[i].size(); ++p)
          f32[i][p] = in.bounds_min[p % 3] + (in.bounds_max[p % 3] - in.bounds_min[p % 3]) * u(rng);
        t.data = f32[i].data();
      } else if (in.kind == OMNID_INPUT_CAMERA) {
        // fx fy cx cy, then a world-from-camera pose 0.6 m above the table looking down, the
        // view of most BEV anchors (a view that sees none would skip its samples).
        t.dtype = OMNID_DTYPE_F32, t.ndim = 3;
        t.shape[2] = 20;
        const float f = 0.9f * float(in.width);
        const std::array<float, 20> camera{f,
                                           f,
                                           0.5f * float(in.width),
                                           0.5f * float(in.height),
                                           1,
                                           0,
                                           0,
                                           0,
                                           0,
                                           -1,
                                           0,
                                           0,
                                           0,
                                           0,
                                           -1,
                                           0.6f,
                                           0,
                                           0,
                                           0,
                                           1};
        f32[i].resize(size_t(frames * 20));
        for (size_t p = 0; p < f32[i].size(); ++p) f32[i][p] = camera[p % 20];
        t.data = f32[i].data();
      } else {
        t.dtype = OMNID_DTYPE_F32, t.ndim = 3;
        t.shape[2] = in.length;
        f32[i].resize(size_t(frames * in.length));
        std::uniform_real_distribution<float> u(-0.3f, 0.3f);
        for (auto& v : f32[i]) v = u(rng);
        t.data = f32[i].data();
      }
      tensors.push_back(t);
    }
    std::vector<const char*> ids(size_t(b), "");
    omnid_observation_batch obs{
        b, spec.n_obs_steps, int32_t(tensors.size()), tensors.data(), ids.data(), ids.data()};
    std::vector<float> cond(size_t(b * spec.cond_dim));
    const size_t chunk = size_t(spec.horizon * spec.action_dim);
    std::vector<float> x(size_t(b) * chunk), eps(x.size());
    std::normal_distribution<float> n01;
    for (auto& v : x) v = n01(rng);
    std::vector<int64_t> t(static_cast<size_t>(b));
    for (auto& v : t) v = int64_t(rng() % uint32_t(spec.schedule.num_train_timesteps));
    const Timing enc = measure(
        [&] {
          const omnid::Status st = expert->Encode(obs, cond.data());
          if (!st.ok()) {
            std::cerr << "encode: " << st.message() << "\n";
            std::exit(1);
          }
        },
        min_time);
    // The family's call: predict at integer timesteps (ddpm), predict_level at a noise level.
    const std::vector<float> level(size_t(b), spec.family == OMNID_FAMILY_FLOW ? 0.5f : 1.0f);
    const Timing step = measure(
        [&] {
          const omnid::Status st =
              spec.family == OMNID_FAMILY_DDPM
                  ? expert->Predict(b, x.data(), t.data(), cond.data(), eps.data())
                  : expert->PredictLevel(b, x.data(), level.data(), cond.data(), eps.data());
          if (!st.ok()) {
            std::cerr << "predict: " << st.message() << "\n";
            std::exit(1);
          }
        },
        min_time);
    const int used = int(std::min<int64_t>(threads, b));
    results.push_back({b, used, enc, step});
  }
  measure_peak();
  std::ostringstream rows;
  for (size_t bi = 0; bi < results.size(); ++bi) {
    const auto& [b, used, enc, step] = results[bi];
    const double peak = used > 1 ? peakn : peak1;
    // encode hands images and point clouds (row x step x camera) to the threads; low-dim is serial.
    const int64_t enc_tasks = (cfg.has_rgb() || cfg.has_bev() ? int64_t(cfg.cameras.size())
                               : cfg.has_points()             ? 1
                                                              : 0) *
                              b * cfg.n_obs_steps;
    const double enc_peak = std::min<int64_t>(threads, enc_tasks) > 1 ? peakn : peak1;
    const double step_rate = step_flops * double(b) / (step.min_ms * 1e-3) / 1e9;
    const double enc_rate = enc_flops * double(b) / (enc.min_ms * 1e-3) / 1e9;
    char buf[640];
    std::snprintf(
        buf, sizeof(buf),
        "%s    {\"batch\": %ld, \"threads\": %d, \"encode_ms\": {\"min\": %.4f, \"median\": %.4f},"
        " \"step_ms\": {\"min\": %.4f, \"median\": %.4f}, \"step_gflops\": %.3f,"
        " \"step_peak_fraction\": %.3f, \"encode_gflops\": %.3f, \"encode_peak_fraction\": %.3f}",
        bi ? ",\n" : "", long(b), used, enc.min_ms, enc.median_ms, step.min_ms, step.median_ms,
        step_rate, step_rate / peak, enc_rate, enc_rate / enc_peak);
    rows << buf;
  }
  char peaks[128];
  if (threads > 1)
    std::snprintf(peaks, sizeof(peaks), "{\"threads_1\": %.3f, \"threads_%d\": %.3f}", peak1,
                  threads, peakn);
  else
    std::snprintf(peaks, sizeof(peaks), "{\"threads_1\": %.3f}", peak1);
  std::printf(
      "{\n  \"expert\": \"%s\", \"modality\": \"%s\", \"isa\": \"%s\", \"cond_dim\": %d, "
      "\"obs_dim\": %d,\n"
      "  \"step_mflop_per_row\": %.3f, \"encode_mflop_per_row\": %.3f,\n"
      "  \"gemm_peak_gflops\": %s,\n  \"rows\": [\n%s\n  ]\n}\n",
      dir.c_str(), spec.modality.c_str(), isa.c_str(), spec.cond_dim, obs_dim, step_flops / 1e6,
      enc_flops / 1e6, peaks, rows.str().c_str());
  return 0;
}
