#include "safetensors_file.h"

#include <yaml-cpp/yaml.h>

#include <cstring>
#include <fstream>
#include <stdexcept>

namespace gate_learned {

int64_t TensorEntry::numel() const {
  int64_t n = 1;
  for (int64_t d : shape) n *= d;
  return n;
}

namespace {
size_t ItemSize(const std::string& dtype) {
  if (dtype == "F64" || dtype == "I64" || dtype == "U64") return 8;
  if (dtype == "F32" || dtype == "I32" || dtype == "U32") return 4;
  if (dtype == "F16" || dtype == "BF16" || dtype == "I16" || dtype == "U16") return 2;
  if (dtype == "I8" || dtype == "U8" || dtype == "BOOL") return 1;
  return 0;
}
}  // namespace

SafetensorsFile SafetensorsFile::Read(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path + ": cannot open");
  unsigned char len_bytes[8];
  if (!in.read(reinterpret_cast<char*>(len_bytes), 8)) throw std::runtime_error(path + ": shorter than 8 bytes");
  uint64_t n = 0;
  for (int i = 7; i >= 0; --i) n = (n << 8) | len_bytes[i];
  in.seekg(0, std::ios::end);
  const uint64_t size = uint64_t(in.tellg());
  if (n > 100u * 1024 * 1024 || 8 + n > size)
    throw std::runtime_error(path + ": header length " + std::to_string(n) + " exceeds the file size " +
                             std::to_string(size));
  in.seekg(8);
  std::string header(size_t(n), '\0');
  in.read(header.data(), std::streamsize(n));
  SafetensorsFile f;
  f.path_ = path;
  f.data_.resize(size_t(size - 8 - n));
  if (!f.data_.empty()) in.read(f.data_.data(), std::streamsize(f.data_.size()));
  if (!in) throw std::runtime_error(path + ": read failed");

  YAML::Node root;
  try {
    root = YAML::Load(header);  // JSON is YAML's flow syntax
  } catch (const std::exception& e) {
    throw std::runtime_error(path + ": bad header JSON: " + e.what());
  }
  if (!root.IsMap()) throw std::runtime_error(path + ": header is not a JSON object");
  for (const auto& kv : root) {
    const std::string name = kv.first.as<std::string>();
    if (name == "__metadata__") continue;
    const YAML::Node& v = kv.second;
    if (!v.IsMap() || !v["dtype"] || !v["shape"] || !v["data_offsets"] || v["data_offsets"].size() != 2)
      throw std::runtime_error(path + ": tensor '" + name + "' lacks dtype, shape or data_offsets");
    TensorEntry e;
    e.dtype = v["dtype"].as<std::string>();
    for (const auto& d : v["shape"]) {
      const int64_t s = d.as<int64_t>();
      if (s < 0) throw std::runtime_error(path + ": tensor '" + name + "' has a negative dimension");
      e.shape.push_back(s);
    }
    e.begin = v["data_offsets"][0].as<uint64_t>();
    e.end = v["data_offsets"][1].as<uint64_t>();
    const size_t item = ItemSize(e.dtype);
    if (item == 0) throw std::runtime_error(path + ": tensor '" + name + "': unknown dtype " + e.dtype);
    if (e.begin > e.end || e.end > f.data_.size() || e.end - e.begin != uint64_t(e.numel()) * item)
      throw std::runtime_error(path + ": tensor '" + name + "': data_offsets do not fit its shape and dtype");
    f.entries_[name] = e;
  }
  return f;
}

const TensorEntry& SafetensorsFile::entry(const std::string& name) const {
  auto it = entries_.find(name);
  if (it == entries_.end()) throw std::runtime_error(path_ + ": no tensor '" + name + "'");
  return it->second;
}

std::vector<float> SafetensorsFile::floats(const std::string& name) const {
  const TensorEntry& e = entry(name);
  if (e.dtype != "F32") throw std::runtime_error(path_ + ": tensor '" + name + "' is " + e.dtype + ", expected F32");
  std::vector<float> out(size_t(e.numel()));
  if (!out.empty()) std::memcpy(out.data(), data_.data() + e.begin, out.size() * sizeof(float));  // little-endian host
  return out;
}

std::vector<int64_t> SafetensorsFile::ints(const std::string& name) const {
  const TensorEntry& e = entry(name);
  if (e.dtype != "I64") throw std::runtime_error(path_ + ": tensor '" + name + "' is " + e.dtype + ", expected I64");
  std::vector<int64_t> out(size_t(e.numel()));
  if (!out.empty()) std::memcpy(out.data(), data_.data() + e.begin, out.size() * sizeof(int64_t));
  return out;
}

}  // namespace gate_learned
