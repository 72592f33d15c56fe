// Offscreen rendering of a MuJoCo model's cameras into RGB and metric depth (OSMesa or EGL).
#pragma once

#include <mujoco/mujoco.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "omnid/sim/observation.h"

namespace omnid::sim {

/// Owns one GL context (OSMesa or EGL) and one MuJoCo render context for one model. Thread
/// contract: the renderer is bound to the thread that created it; create one per worker thread.
class OffscreenRenderer {
 public:
  /// Fails (nullptr, *error set) when no GL context can be created or the model's offscreen buffer
  /// (visual/global offwidth, offheight) is smaller than width x height.
  static std::unique_ptr<OffscreenRenderer> Create(const mjModel* model, int width, int height,
                                                   std::string* error);
  ~OffscreenRenderer();
  OffscreenRenderer(const OffscreenRenderer&) = delete;
  OffscreenRenderer& operator=(const OffscreenRenderer&) = delete;

  /// Renders camera `camera_id` of the current state (mj_forward must have run). Fills rgb, depth
  /// (linearized to metres with the model's near/far planes;
  /// 0 where nothing was drawn), intrinsics and extrinsics of `view`.
  void Render(const mjModel* model, mjData* data, int camera_id, CameraView* view);
  /// Renders camera `camera_id`'s segmentation (MuJoCo's segment + id-colour pass, no lighting or
  /// antialiasing) into view->mask: per pixel body_labels[body of the geom drawn there], 0 where
  /// no geom is drawn or the body is not in body_labels (indexed by body id, size nbody).
  void RenderMask(const mjModel* model, mjData* data, int camera_id,
                  const std::vector<std::uint8_t>& body_labels, CameraView* view);

  int width() const { return width_; }
  int height() const { return height_; }

 private:
  OffscreenRenderer() = default;
  // Renders camera_id into gl_'s buffers: colour and depth, or (segment) the segmentation ids.
  void RenderPass(const mjModel* model, mjData* data, int camera_id, bool segment);
  struct Gl;
  std::unique_ptr<Gl> gl_;
  int width_ = 0, height_ = 0;
};

/// "osmesa" or "egl": the process's GL backend (OMNID_SIM_GL=osmesa|egl, default EGL when
/// /dev/nvidia0 exists, else OSMesa), or "unavailable: <why>". Loads it on first call.
std::string RenderingBackend();

/// Intrinsics of a MuJoCo camera (vertical field of view fovy, square pixels) for an image size.
CameraIntrinsics IntrinsicsFromFovy(double fovy_degrees, int width, int height);

/// World-from-camera (OpenCV axes) of camera `camera_id` from data->cam_xpos / cam_xmat.
std::array<double, 16> WorldFromCamera(const mjModel* model, const mjData* data, int camera_id);

/// MuJoCo depth-buffer value d in [0, 1] to metres: near / (1 - d (1 - near / far)).
inline float LinearizeDepth(float d, double near, double far) {
  return static_cast<float>(near / (1.0 - d * (1.0 - near / far)));
}

}  // namespace omnid::sim
