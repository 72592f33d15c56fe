// SafetensorsFile: reads a .safetensors file (8-byte little-endian header size, a JSON header of
// {name: {dtype, shape, data_offsets}} plus optional "__metadata__", then the data buffer).
// Tensors are converted to float32 on request; the reader accepts any tensor order and gaps.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace omnid::dp_native {

struct TensorEntry {
  std::string dtype;           // "F32", "F16", "BF16", "F64", "I64", "U8", ...
  std::vector<int64_t> shape;  // row-major
  uint64_t begin = 0, end = 0;  // byte offsets into the data buffer
  int64_t numel() const;
};

class SafetensorsFile {
 public:
  // Reads and validates the whole file; throws std::runtime_error naming the file and the cause
  // (truncated, header not JSON, offsets outside the buffer or not matching dtype x shape).
  static SafetensorsFile Read(const std::string& path);

  const std::string& path() const { return path_; }
  const std::map<std::string, TensorEntry>& tensors() const { return tensors_; }
  const std::map<std::string, std::string>& metadata() const { return metadata_; }
  bool contains(const std::string& name) const { return tensors_.count(name) != 0; }
  const TensorEntry& entry(const std::string& name) const;

  // The tensor as float32 (F32, F64, F16, BF16 and integer dtypes are converted).
  std::vector<float> floats(const std::string& name) const;
  // The tensor as int64 (integer dtypes only).
  std::vector<int64_t> ints(const std::string& name) const;
  // Raw bytes of a U8 tensor.
  std::vector<uint8_t> bytes(const std::string& name) const;

 private:
  std::string path_;
  std::vector<char> data_;  // the data buffer (everything after the header)
  std::map<std::string, TensorEntry> tensors_;
  std::map<std::string, std::string> metadata_;
};

std::string shape_string(const std::vector<int64_t>& shape);

}  // namespace omnid::dp_native
