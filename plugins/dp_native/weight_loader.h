// WeightLoader: takes named tensors out of a SafetensorsFile under a prefix, checking each shape,
// and remembers which it took so that tensors the network does not use can be reported.
#pragma once

#include <set>
#include <string>
#include <vector>

#include "omnid_safetensors.hpp"

namespace omnid::dp_native {

using omnid::sdk::SafetensorsFile;
using omnid::sdk::shape_string;
using omnid::sdk::TensorEntry;

class WeightLoader {
 public:
  // bf16: the layers loaded through it also pack their weights for bf16 products
  // (expert.yaml `precision: bf16`, bf16_gemm.h).
  WeightLoader(const SafetensorsFile& file, std::string prefix, bool bf16 = false)
      : file_(file), prefix_(std::move(prefix)), bf16_(bf16) {}

  // The tensor prefix + name as float32; throws naming the tensor if it is missing or its shape
  // differs from `shape`.
  std::vector<float> get(const std::string& name, const std::vector<int64_t>& shape) const;
  // Names under the prefix that were never taken (a network smaller than the file's).
  std::vector<std::string> unused() const;
  const std::string& prefix() const { return prefix_; }
  bool bf16() const { return bf16_; }

 private:
  const SafetensorsFile& file_;
  std::string prefix_;
  bool bf16_ = false;
  mutable std::set<std::string> used_;
};

}  // namespace omnid::dp_native
