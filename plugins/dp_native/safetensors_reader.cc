#include "safetensors_reader.h"

#include <yaml-cpp/yaml.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <stdexcept>

namespace omnid::dp_native {
namespace {

constexpr uint64_t kMaxHeader = 100ull * 1024 * 1024;

size_t dtype_size(const std::string& d) {
  if (d == "F64" || d == "I64" || d == "U64") return 8;
  if (d == "F32" || d == "I32" || d == "U32") return 4;
  if (d == "F16" || d == "BF16" || d == "I16" || d == "U16") return 2;
  if (d == "I8" || d == "U8" || d == "BOOL") return 1;
  return 0;
}

float half_to_float(uint16_t h) {
  const uint32_t sign = uint32_t(h >> 15) << 31;
  const int exp = (h >> 10) & 0x1f;
  const uint32_t mant = h & 0x3ff;
  float v;
  if (exp == 0) {
    v = std::ldexp(float(mant), -24);
  } else if (exp == 31) {
    v = mant ? std::nanf("") : INFINITY;
  } else {
    v = std::ldexp(float(mant | 0x400), exp - 25);
  }
  return sign ? -v : v;
}

template <typename T>
T load(const char* p) {
  T v;
  std::memcpy(&v, p, sizeof(T));  // the format is little-endian, as is every target we build for
  return v;
}

}  // namespace

int64_t TensorEntry::numel() const {
  int64_t n = 1;
  for (int64_t d : shape) n *= d;
  return n;
}

std::string shape_string(const std::vector<int64_t>& shape) {
  std::string s = "[";
  for (size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  return s + "]";
}

SafetensorsFile SafetensorsFile::Read(const std::string& path) {
  SafetensorsFile f;
  f.path_ = path;
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path + ": cannot open");
  in.seekg(0, std::ios::end);
  const auto size = uint64_t(in.tellg());
  in.seekg(0);
  if (size < 8) throw std::runtime_error(path + ": truncated (no header size)");
  char len_bytes[8];
  in.read(len_bytes, 8);
  const auto header_len = load<uint64_t>(len_bytes);
  if (header_len > kMaxHeader || 8 + header_len > size)
    throw std::runtime_error(path + ": header size " + std::to_string(header_len) +
                             " exceeds the file");
  std::string header(header_len, '\0');
  in.read(header.data(), std::streamsize(header_len));
  f.data_.resize(size - 8 - header_len);
  in.read(f.data_.data(), std::streamsize(f.data_.size()));
  if (!in) throw std::runtime_error(path + ": read failed");

  // JSON is a subset of YAML's flow style, so yaml-cpp parses the header.
  YAML::Node root;
  try {
    root = YAML::Load(header);
  } catch (const YAML::Exception& e) {
    throw std::runtime_error(path + ": header is not JSON: " + e.what());
  }
  if (!root.IsMap()) throw std::runtime_error(path + ": header is not a JSON object");
  for (const auto& kv : root) {
    const std::string name = kv.first.as<std::string>();
    const YAML::Node& v = kv.second;
    if (name == "__metadata__") {
      if (v.IsMap())
        for (const auto& m : v) f.metadata_[m.first.as<std::string>()] = m.second.as<std::string>();
      continue;
    }
    TensorEntry e;
    try {
      e.dtype = v["dtype"].as<std::string>();
      for (const auto& d : v["shape"]) e.shape.push_back(d.as<int64_t>());
      e.begin = v["data_offsets"][0].as<uint64_t>();
      e.end = v["data_offsets"][1].as<uint64_t>();
    } catch (const YAML::Exception&) {
      throw std::runtime_error(path + ": tensor '" + name + "': malformed entry");
    }
    const size_t es = dtype_size(e.dtype);
    if (es == 0) throw std::runtime_error(path + ": tensor '" + name + "': unknown dtype " + e.dtype);
    for (int64_t d : e.shape)
      if (d < 0) throw std::runtime_error(path + ": tensor '" + name + "': negative dimension");
    if (e.end < e.begin || e.end > f.data_.size())
      throw std::runtime_error(path + ": tensor '" + name + "': data offsets outside the file");
    if (e.end - e.begin != uint64_t(e.numel()) * es)
      throw std::runtime_error(path + ": tensor '" + name + "': " + std::to_string(e.end - e.begin) +
                               " bytes for " + e.dtype + " " + shape_string(e.shape));
    f.tensors_.emplace(name, std::move(e));
  }
  return f;
}

const TensorEntry& SafetensorsFile::entry(const std::string& name) const {
  auto it = tensors_.find(name);
  if (it == tensors_.end()) throw std::runtime_error(path_ + ": no tensor '" + name + "'");
  return it->second;
}

std::vector<float> SafetensorsFile::floats(const std::string& name) const {
  const TensorEntry& e = entry(name);
  const char* p = data_.data() + e.begin;
  const int64_t n = e.numel();
  std::vector<float> out(static_cast<size_t>(n));
  const std::string& d = e.dtype;
  for (int64_t i = 0; i < n; ++i) {
    float v;
    if (d == "F32") v = load<float>(p + 4 * i);
    else if (d == "F64") v = float(load<double>(p + 8 * i));
    else if (d == "F16") v = half_to_float(load<uint16_t>(p + 2 * i));
    else if (d == "BF16") {
      const uint32_t bits = uint32_t(load<uint16_t>(p + 2 * i)) << 16;
      std::memcpy(&v, &bits, 4);
    } else if (d == "I64") v = float(load<int64_t>(p + 8 * i));
    else if (d == "I32") v = float(load<int32_t>(p + 4 * i));
    else if (d == "U8") v = float(uint8_t(p[i]));
    else throw std::runtime_error(path_ + ": tensor '" + name + "': cannot read " + d + " as float");
    out[size_t(i)] = v;
  }
  return out;
}

std::vector<int64_t> SafetensorsFile::ints(const std::string& name) const {
  const TensorEntry& e = entry(name);
  const char* p = data_.data() + e.begin;
  std::vector<int64_t> out(size_t(e.numel()));
  for (size_t i = 0; i < out.size(); ++i) {
    if (e.dtype == "I64") out[i] = load<int64_t>(p + 8 * i);
    else if (e.dtype == "I32") out[i] = load<int32_t>(p + 4 * i);
    else throw std::runtime_error(path_ + ": tensor '" + name + "': not an integer tensor");
  }
  return out;
}

std::vector<uint8_t> SafetensorsFile::bytes(const std::string& name) const {
  const TensorEntry& e = entry(name);
  if (e.dtype != "U8") throw std::runtime_error(path_ + ": tensor '" + name + "': not U8");
  const auto* p = reinterpret_cast<const uint8_t*>(data_.data() + e.begin);
  return std::vector<uint8_t>(p, p + e.numel());
}

}  // namespace omnid::dp_native
