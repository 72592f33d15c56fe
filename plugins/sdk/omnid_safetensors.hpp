// omnid_safetensors.hpp: a header-only reader of .safetensors files for plugins (the format
// omnid_train exports: an 8-byte little-endian header size, a JSON header of
// {name: {dtype, shape, data_offsets}} plus an optional "__metadata__" of strings, then the data
// buffer). The whole file is read and validated at once; tensors are converted on request.
// Needs nlohmann/json (header-only; CMake target nlohmann_json::nlohmann_json). Used by dp_native
// and gate_learned.
//
//   const auto f = omnid::sdk::SafetensorsFile::Read(path);   // throws std::runtime_error
//   std::vector<float> w = f.floats("layers.0.weight");       // F32, F64, F16, BF16, I64, I32, U8
#pragma once

#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

namespace omnid::sdk {

struct TensorEntry {
  std::string dtype;            // "F32", "F16", "BF16", "F64", "I64", "U8", ...
  std::vector<int64_t> shape;   // row-major
  uint64_t begin = 0, end = 0;  // byte offsets into the data buffer
  int64_t numel() const {
    int64_t n = 1;
    for (int64_t d : shape) n *= d;
    return n;
  }
};

inline std::string shape_string(const std::vector<int64_t>& shape) {
  std::string s = "[";
  for (size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  return s + "]";
}

namespace safetensors_detail {

constexpr uint64_t kMaxHeader = 100ull * 1024 * 1024;

inline size_t dtype_size(const std::string& d) {
  if (d == "F64" || d == "I64" || d == "U64") return 8;
  if (d == "F32" || d == "I32" || d == "U32") return 4;
  if (d == "F16" || d == "BF16" || d == "I16" || d == "U16") return 2;
  if (d == "I8" || d == "U8" || d == "BOOL") return 1;
  return 0;
}

inline float half_to_float(uint16_t h) {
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

// dtype size x shape in bytes, or UINT64_MAX when the product overflows (no file is that big).
inline uint64_t checked_bytes(const std::vector<int64_t>& shape, size_t es) {
  uint64_t n = es;
  for (int64_t dim : shape)
    if (__builtin_mul_overflow(n, uint64_t(dim), &n)) return UINT64_MAX;
  return n;
}

}  // namespace safetensors_detail

class SafetensorsFile {
 public:
  // Reads and validates the whole file; throws std::runtime_error naming the file and the cause
  // (truncated, header not JSON, a malformed entry, offsets outside the buffer or not matching
  // dtype x shape). Tensors may come in any order and with gaps between them.
  static SafetensorsFile Read(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw std::runtime_error(path + ": cannot open");
    in.seekg(0, std::ios::end);
    const auto size = uint64_t(in.tellg());
    in.seekg(0);
    std::string bytes(size, '\0');
    in.read(bytes.data(), std::streamsize(size));
    if (!in) throw std::runtime_error(path + ": read failed");
    return Parse(path, bytes);
  }

  // The same from a file's bytes; `path` only labels the errors (fuzzing, tests, memory-held
  // models).
  static SafetensorsFile Parse(const std::string& path, const std::string& bytes) {
    namespace d = safetensors_detail;
    SafetensorsFile f;
    f.path_ = path;
    const uint64_t size = bytes.size();
    if (size < 8) throw std::runtime_error(path + ": truncated (no header size)");
    const auto header_len = d::load<uint64_t>(bytes.data());
    if (header_len > d::kMaxHeader || 8 + header_len > size)
      throw std::runtime_error(path + ": header size " + std::to_string(header_len) +
                               " exceeds the file");
    const std::string header = bytes.substr(8, header_len);
    f.data_.assign(bytes.begin() + std::ptrdiff_t(8 + header_len), bytes.end());

    nlohmann::json root;
    try {
      root = nlohmann::json::parse(header);
    } catch (const nlohmann::json::exception& e) {
      throw std::runtime_error(path + ": header is not JSON: " + e.what());
    }
    if (!root.is_object()) throw std::runtime_error(path + ": header is not a JSON object");
    for (const auto& [name, v] : root.items()) {
      if (name == "__metadata__") {
        if (v.is_object())
          for (const auto& [k, m] : v.items())
            f.metadata_[k] = m.is_string() ? m.get<std::string>() : m.dump();
        continue;
      }
      TensorEntry e;
      try {
        e.dtype = v.at("dtype").get<std::string>();
        for (const auto& dim : v.at("shape")) e.shape.push_back(dim.get<int64_t>());
        const auto& off = v.at("data_offsets");
        if (!off.is_array() || off.size() != 2) throw std::runtime_error("");
        e.begin = off[0].get<uint64_t>();
        e.end = off[1].get<uint64_t>();
      } catch (const std::exception&) {
        throw std::runtime_error(path + ": tensor '" + name + "': malformed entry");
      }
      const size_t es = d::dtype_size(e.dtype);
      if (es == 0)
        throw std::runtime_error(path + ": tensor '" + name + "': unknown dtype " + e.dtype);
      for (int64_t dim : e.shape)
        if (dim < 0) throw std::runtime_error(path + ": tensor '" + name + "': negative dimension");
      if (e.end < e.begin || e.end > f.data_.size())
        throw std::runtime_error(path + ": tensor '" + name + "': data offsets outside the file");
      if (e.end - e.begin != d::checked_bytes(e.shape, es))
        throw std::runtime_error(path + ": tensor '" + name +
                                 "': " + std::to_string(e.end - e.begin) + " bytes for " + e.dtype +
                                 " " + shape_string(e.shape));
      f.tensors_.emplace(name, std::move(e));
    }
    return f;
  }

  const std::string& path() const { return path_; }
  const std::map<std::string, TensorEntry>& tensors() const { return tensors_; }
  const std::map<std::string, std::string>& metadata() const { return metadata_; }
  bool contains(const std::string& name) const { return tensors_.count(name) != 0; }

  const TensorEntry& entry(const std::string& name) const {
    auto it = tensors_.find(name);
    if (it == tensors_.end()) throw std::runtime_error(path_ + ": no tensor '" + name + "'");
    return it->second;
  }

  // The tensor as float32 (F32, F64, F16, BF16, I64, I32 and U8 are converted).
  std::vector<float> floats(const std::string& name) const {
    namespace d = safetensors_detail;
    const TensorEntry& e = entry(name);
    const char* p = data_.data() + e.begin;
    const int64_t n = e.numel();
    std::vector<float> out(static_cast<size_t>(n));
    const std::string& t = e.dtype;
    for (int64_t i = 0; i < n; ++i) {
      float v;
      if (t == "F32")
        v = d::load<float>(p + 4 * i);
      else if (t == "F64")
        v = float(d::load<double>(p + 8 * i));
      else if (t == "F16")
        v = d::half_to_float(d::load<uint16_t>(p + 2 * i));
      else if (t == "BF16") {
        const uint32_t bits = uint32_t(d::load<uint16_t>(p + 2 * i)) << 16;
        std::memcpy(&v, &bits, 4);
      } else if (t == "I64")
        v = float(d::load<int64_t>(p + 8 * i));
      else if (t == "I32")
        v = float(d::load<int32_t>(p + 4 * i));
      else if (t == "U8")
        v = float(uint8_t(p[i]));
      else
        throw std::runtime_error(path_ + ": tensor '" + name + "': cannot read " + t + " as float");
      out[size_t(i)] = v;
    }
    return out;
  }

  // The tensor as int64 (I64 and I32 only).
  std::vector<int64_t> ints(const std::string& name) const {
    namespace d = safetensors_detail;
    const TensorEntry& e = entry(name);
    const char* p = data_.data() + e.begin;
    std::vector<int64_t> out(size_t(e.numel()));
    for (size_t i = 0; i < out.size(); ++i) {
      if (e.dtype == "I64")
        out[i] = d::load<int64_t>(p + 8 * i);
      else if (e.dtype == "I32")
        out[i] = d::load<int32_t>(p + 4 * i);
      else
        throw std::runtime_error(path_ + ": tensor '" + name + "': not an integer tensor");
    }
    return out;
  }

  // The raw bytes of a U8 tensor.
  std::vector<uint8_t> bytes(const std::string& name) const {
    const TensorEntry& e = entry(name);
    if (e.dtype != "U8") throw std::runtime_error(path_ + ": tensor '" + name + "': not U8");
    const auto* p = reinterpret_cast<const uint8_t*>(data_.data() + e.begin);
    return std::vector<uint8_t>(p, p + e.numel());
  }

 private:
  std::string path_;
  std::vector<char> data_;  // the data buffer (everything after the header)
  std::map<std::string, TensorEntry> tensors_;
  std::map<std::string, std::string> metadata_;
};

}  // namespace omnid::sdk
