#include "omnid/sim/server_source.h"

#include <cmath>
#include <sstream>

namespace omnid::sim {

bool ParseWeights(const std::string& text, std::map<std::string, double>* weights,
                  std::string* error) {
  weights->clear();
  if (text.empty()) return true;
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) {
    const auto eq = item.find('=');
    if (eq == std::string::npos || eq == 0) {
      *error = "--weights: expected name=weight, got '" + item + "'";
      return false;
    }
    const std::string name = item.substr(0, eq), value = item.substr(eq + 1);
    double w = 0;
    try {
      size_t used = 0;
      w = std::stod(value, &used);
      if (used != value.size()) throw std::invalid_argument(value);
    } catch (const std::exception&) {
      *error = "--weights: '" + value + "' for " + name + " is not a number";
      return false;
    }
    if (!std::isfinite(w)) {
      *error = "--weights: weight of " + name + " is not finite";
      return false;
    }
    if (!weights->emplace(name, w).second) {
      *error = "--weights: " + name + " given twice";
      return false;
    }
  }
  return true;
}

ActionSourceFactory MakeServerSourceFactory(const ServerSourceOptions& options,
                                            std::string* error) {
  *error = "the gRPC action source (rollout --server " + options.target +
           ") is not built yet; use --oracle";
  return {};
}

}  // namespace omnid::sim
