#include "weight_loader.h"

#include <stdexcept>

namespace omnid::dp_native {

std::vector<float> WeightLoader::get(const std::string& name,
                                     const std::vector<int64_t>& shape) const {
  const std::string full = prefix_ + name;
  if (!file_.contains(full))
    throw std::runtime_error(file_.path() + ": missing tensor '" + full + "' (expected " +
                             shape_string(shape) + ")");
  const TensorEntry& e = file_.entry(full);
  if (e.shape != shape)
    throw std::runtime_error(file_.path() + ": tensor '" + full + "' has shape " +
                             shape_string(e.shape) + ", expected " + shape_string(shape));
  used_.insert(full);
  return file_.floats(full);
}

std::vector<std::string> WeightLoader::unused() const {
  std::vector<std::string> out;
  for (const auto& [name, e] : file_.tensors())
    if (name.rfind(prefix_, 0) == 0 && !used_.count(name)) out.push_back(name);
  return out;
}

}  // namespace omnid::dp_native
