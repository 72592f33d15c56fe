#include "observation_json.h"

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

namespace omnid::client {
namespace {

std::string ReadFile(const std::string& path, std::string* data) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return "cannot read " + path;
  std::stringstream ss;
  ss << f.rdbuf();
  *data = ss.str();
  return "";
}

std::string Resolve(const std::string& base, const std::string& p) {
  std::filesystem::path path(p);
  if (path.is_relative() && !base.empty()) path = std::filesystem::path(base) / path;
  return path.string();
}

std::string ParseObservation(const nlohmann::json& j, const std::string& base,
                             const std::string& where, v1::Observation* o) {
  if (!j.is_object()) return where + ": expected an object";
  if (j.contains("proprio")) {
    for (const auto& v : j["proprio"]) o->add_proprio(v.get<float>());
  }
  if (j.contains("timestamp")) o->set_timestamp(j["timestamp"].get<double>());
  if (j.contains("views")) {
    for (const auto& [name, v] : j["views"].items()) {
      v1::CameraView& view = (*o->mutable_views())[name];
      const std::string vw = where + ".views." + name;
      if (v.contains("rgb")) {
        if (auto e = ImageFromFile(Resolve(base, v["rgb"].get<std::string>()), view.mutable_rgb());
            !e.empty())
          return vw + ".rgb: " + e;
      }
      if (v.contains("depth")) {
        if (auto e =
                DepthFromFile(Resolve(base, v["depth"].get<std::string>()), view.mutable_depth());
            !e.empty())
          return vw + ".depth: " + e;
      }
      if (v.contains("intrinsics")) {
        const auto& k = v["intrinsics"];
        if (!k.is_array() || k.size() != 4) return vw + ".intrinsics: expected [fx, fy, cx, cy]";
        auto* in = view.mutable_intrinsics();
        in->set_fx(k[0].get<float>());
        in->set_fy(k[1].get<float>());
        in->set_cx(k[2].get<float>());
        in->set_cy(k[3].get<float>());
      }
      if (v.contains("extrinsics")) {
        for (const auto& row : v["extrinsics"]) {
          if (row.is_array()) {
            for (const auto& x : row) view.add_extrinsics(x.get<float>());
          } else {
            view.add_extrinsics(row.get<float>());
          }
        }
      }
    }
  }
  if (j.contains("extra")) {
    for (const auto& [name, v] : j["extra"].items()) {
      v1::Tensor& t = (*o->mutable_extra())[name];
      for (const auto& x : v) t.add_values(x.get<float>());
      t.add_shape(t.values_size());
    }
  }
  return "";
}

}  // namespace

std::string ImageFromFile(const std::string& path, v1::Image* out) {
  std::string data;
  if (auto e = ReadFile(path, &data); !e.empty()) return e;
  const bool png = data.size() > 4 && data.compare(0, 4, "\x89PNG") == 0;
  out->set_encoding(png ? v1::IMAGE_ENCODING_PNG : v1::IMAGE_ENCODING_JPEG);
  out->set_data(std::move(data));
  return "";
}

std::string DepthFromFile(const std::string& path, v1::DepthImage* out) {
  std::string data;
  if (auto e = ReadFile(path, &data); !e.empty()) return e;
  out->set_encoding(v1::DEPTH_ENCODING_PNG16_MM);
  out->set_data(std::move(data));
  return "";
}

std::string ObservationsFromJson(const std::string& json_text, const std::string& base_dir,
                                 v1::PredictRequest* request) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(json_text);
  } catch (const std::exception& e) {
    return std::string("not valid JSON: ") + e.what();
  }
  try {
    if (j.is_object() && j.contains("observations")) {
      const auto& list = j["observations"];
      if (!list.is_array()) return "observations: expected a list";
      for (size_t i = 0; i < list.size(); ++i) {
        if (auto e = ParseObservation(list[i], base_dir, "observations[" + std::to_string(i) + "]",
                                      request->add_observations());
            !e.empty())
          return e;
      }
      return "";
    }
    return ParseObservation(j, base_dir, "observation", request->add_observations());
  } catch (const nlohmann::json::exception& e) {
    return std::string("unexpected JSON value: ") + e.what();
  }
}

}  // namespace omnid::client
