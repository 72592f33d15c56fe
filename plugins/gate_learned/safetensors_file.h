// A minimal safetensors reader for gate_learned: the whole file in memory, F32 tensors by name.
// Layout: u64 little-endian header size N, N bytes of JSON ({name: {dtype, shape, data_offsets}},
// optional "__metadata__"), then the data buffer the offsets point into.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace gate_learned {

struct TensorEntry {
  std::string dtype;
  std::vector<int64_t> shape;
  uint64_t begin = 0, end = 0;  // into the data buffer
  int64_t numel() const;
};

class SafetensorsFile {
 public:
  // Throws std::runtime_error naming the file and the problem.
  static SafetensorsFile Read(const std::string& path);

  bool contains(const std::string& name) const { return entries_.count(name) != 0; }
  const TensorEntry& entry(const std::string& name) const;
  const std::map<std::string, TensorEntry>& entries() const { return entries_; }
  // F32 tensors only (throws otherwise).
  std::vector<float> floats(const std::string& name) const;
  // I64 tensors only (tests).
  std::vector<int64_t> ints(const std::string& name) const;

 private:
  std::string path_;
  std::vector<char> data_;  // the data buffer
  std::map<std::string, TensorEntry> entries_;
};

}  // namespace gate_learned
