// Observations from JSON, for omnid-cli and scripts:
//   {"observations": [{"proprio": [..], "views": {"front": {"rgb": "img.png", "depth": "d.png",
//     "intrinsics": [fx, fy, cx, cy], "extrinsics": [16 values]}}, "extra": {"k": [..]}}]}
// Image paths are relative to the JSON file; .png/.jpg RGB files are sent encoded as they are,
// a depth .png is sent as 16-bit millimetres. A top-level object with "proprio"/"views" is
// taken as a single observation.
#pragma once

#include <string>

#include "omnid/v1/policy.pb.h"

namespace omnid::client {

// Appends the observations in `json_text` to `request`. Returns "" or an error message.
std::string ObservationsFromJson(const std::string& json_text, const std::string& base_dir,
                                 v1::PredictRequest* request);

// An image file as a proto Image (PNG or JPEG by extension / magic bytes).
std::string ImageFromFile(const std::string& path, v1::Image* out);
std::string DepthFromFile(const std::string& path, v1::DepthImage* out);

}  // namespace omnid::client
