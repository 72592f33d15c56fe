// omnid-sim render: a picture of every camera after reset.
#include <iostream>

#include "omnid/sim/pictures.h"
#include "options.h"

namespace omnid::sim::cli {
namespace {

struct RenderFlags {
  EnvFlags env;
  int seeds = 2;
  std::string out = "render.png", out_dir = ".";
  int scale = 0;  // 0: about 252 px per view
};

void RenderOne(const EnvConfig& config, const RenderFlags& f, const std::string& out) {
  const int scale = f.scale > 0 ? f.scale : std::max(1, 252 / config.image_width);
  std::string error;
  auto env = TabletopEnv::Create(config, &error);
  if (!env) throw std::runtime_error(error);
  std::vector<cv::Mat> rows;
  for (int i = 0; i < f.seeds; ++i) {
    env->Reset(f.env.seed + i);
    const std::string label =
        std::string(VariantName(config.variant)) + " s" + std::to_string(f.env.seed + i);
    rows.push_back(ComposeViews(env->Observe(true), scale, true, label));
  }
  if (!WritePng(out, StackRows(rows))) throw std::runtime_error("cannot write " + out);
  std::cout << out << "\n";
}

// --variant all --out-dir DIR writes DIR/<variant>.png for every variant (docs/variants).
int Render(const RenderFlags& f) {
  if (f.env.variant != "all") {
    RenderOne(ToEnvConfig(f.env), f, f.out);
    return 0;
  }
  EnvFlags one = f.env;
  one.variant = "nominal";
  EnvConfig config = ToEnvConfig(one);
  const bool masks = config.masks;
  for (Variant v : AllVariants()) {
    config.variant = v;
    config.masks = masks || v == Variant::kMaskNoise;  // its picture is of the masks
    RenderOne(config, f, f.out_dir + "/" + std::string(VariantName(v)) + ".png");
  }
  return 0;
}

}  // namespace

void AddRender(CLI::App* app, Command* run) {
  auto f = std::make_shared<RenderFlags>();
  CLI::App* sub = app->add_subcommand("render", "A picture of every camera after reset");
  AddEnvFlags(sub, &f->env);
  sub->add_option("--seeds", f->seeds, "rows (one seed each)")
      ->check(Integer(1))
      ->capture_default_str();
  sub->add_option("--out", f->out, "FILE.png")->capture_default_str();
  sub->add_option("--out-dir", f->out_dir, "with --variant all: DIR/<variant>.png")
      ->capture_default_str();
  sub->add_option("--scale", f->scale, "picture scale (0: about 252 px a view)")->check(Integer(0));
  OnChosen<RenderFlags>(sub, run, f, Render);
}

}  // namespace omnid::sim::cli
