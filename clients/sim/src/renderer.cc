#include "omnid/sim/renderer.h"

#include <algorithm>
#include <cmath>
#include <mutex>
#include <vector>

#include "gl_context.h"

namespace omnid::sim {

struct OffscreenRenderer::Gl {
  std::unique_ptr<GlContext> context_gl;
  mjvScene scene;
  mjvOption option;
  mjrContext context;
  bool scene_made = false, context_made = false;
  std::vector<unsigned char> rgb;
  std::vector<float> depth;
};

std::unique_ptr<OffscreenRenderer> OffscreenRenderer::Create(const mjModel* model, int width,
                                                             int height, std::string* error) {
  if (width > model->vis.global.offwidth || height > model->vis.global.offheight) {
    *error = "image " + std::to_string(width) + "x" + std::to_string(height) +
             " exceeds the model's offscreen buffer";
    return nullptr;
  }
  std::unique_ptr<OffscreenRenderer> r(new OffscreenRenderer());
  r->width_ = width;
  r->height_ = height;
  r->gl_ = std::make_unique<Gl>();
  Gl& gl = *r->gl_;
  // mjr_makeContext loads GL entry points into MuJoCo's process-wide table: one at a time.
  static std::mutex creation;
  std::lock_guard<std::mutex> lock(creation);
  gl.context_gl = GlContext::Create(width, height, error);
  if (!gl.context_gl) return nullptr;
  mjv_defaultScene(&gl.scene);
  mjv_defaultOption(&gl.option);
  mjr_defaultContext(&gl.context);
  mjv_makeScene(model, &gl.scene, 2000);
  gl.scene_made = true;
  mjr_makeContext(model, &gl.context, mjFONTSCALE_100);
  gl.context_made = true;
  mjr_setBuffer(mjFB_OFFSCREEN, &gl.context);
  if (gl.context.currentBuffer != mjFB_OFFSCREEN) {
    *error = "MuJoCo offscreen framebuffer unavailable";
    return nullptr;
  }
  gl.rgb.resize(static_cast<size_t>(width) * height * 3);
  gl.depth.resize(static_cast<size_t>(width) * height);
  return r;
}

OffscreenRenderer::~OffscreenRenderer() {
  if (!gl_) return;
  if (gl_->context_gl) gl_->context_gl->MakeCurrent();
  if (gl_->context_made) mjr_freeContext(&gl_->context);
  if (gl_->scene_made) mjv_freeScene(&gl_->scene);
}

std::string RenderingBackend() {
  const std::string& error = LoadGlBackend();
  if (!error.empty()) return "unavailable: " + error;
  return ActiveGlBackend() == GlBackend::kEgl ? "egl" : "osmesa";
}

CameraIntrinsics IntrinsicsFromFovy(double fovy_degrees, int width, int height) {
  CameraIntrinsics k;
  const double f = 0.5 * height / std::tan(0.5 * fovy_degrees * M_PI / 180.0);
  k.fx = f;
  k.fy = f;
  k.cx = 0.5 * (width - 1);
  k.cy = 0.5 * (height - 1);
  k.width = width;
  k.height = height;
  return k;
}

std::array<double, 16> WorldFromCamera(const mjModel* model, const mjData* data, int camera_id) {
  // MuJoCo's camera frame: x right, y up, looks along -z. OpenCV's: x right, y down, z forward,
  // so the y and z columns flip sign.
  const mjtNum* r = data->cam_xmat + 9 * camera_id;
  const mjtNum* p = data->cam_xpos + 3 * camera_id;
  return {r[0], -r[1], -r[2], p[0],  //
          r[3], -r[4], -r[5], p[1],  //
          r[6], -r[7], -r[8], p[2],  //
          0,    0,     0,     1};
}

void OffscreenRenderer::RenderPass(const mjModel* model, mjData* data, int camera_id,
                                   bool segment) {
  // OSMesa (llvmpipe) crashed inside mjr_render with four environments rendering at once (a
  // SIGSEGV in libOSMesa, about once per 50-episode stack cell with masks on 2 cores), so its
  // renders take turns; llvmpipe spreads each render over its own threads anyway. EGL renders
  // on the GPU in parallel.
  static std::mutex osmesa;
  std::unique_lock<std::mutex> turn(osmesa, std::defer_lock);
  if (ActiveGlBackend() == GlBackend::kOsMesa) turn.lock();
  Gl& gl = *gl_;
  gl.context_gl->MakeCurrent();
  mjvCamera cam;
  mjv_defaultCamera(&cam);
  cam.type = mjCAMERA_FIXED;
  cam.fixedcamid = camera_id;
  mjv_updateScene(model, data, &gl.option, nullptr, &cam, mjCAT_ALL, &gl.scene);
  // The segmentation pass: colour = segid + 1, segid = index into scene.geoms, no lighting.
  gl.scene.flags[mjRND_SEGMENT] = segment;
  gl.scene.flags[mjRND_IDCOLOR] = segment;
  const mjrRect viewport = {0, 0, width_, height_};
  mjr_setBuffer(mjFB_OFFSCREEN, &gl.context);
  mjr_render(viewport, &gl.scene, &gl.context);
  gl.scene.flags[mjRND_SEGMENT] = 0;
  gl.scene.flags[mjRND_IDCOLOR] = 0;
  mjr_readPixels(gl.rgb.data(), segment ? nullptr : gl.depth.data(), viewport, &gl.context);
}

void OffscreenRenderer::Render(const mjModel* model, mjData* data, int camera_id,
                               CameraView* view) {
  Gl& gl = *gl_;
  RenderPass(model, data, camera_id, false);

  const double extent = model->stat.extent;
  const double near = model->vis.map.znear * extent;
  const double far = model->vis.map.zfar * extent;
  const size_t w = static_cast<size_t>(width_), h = static_cast<size_t>(height_);
  view->rgb.resize(w * h * 3);
  view->depth.resize(w * h);
  for (size_t row = 0; row < h; ++row) {
    const size_t src = h - 1 - row;  // OpenGL's first row is the bottom one
    std::copy_n(gl.rgb.data() + src * w * 3, w * 3, view->rgb.data() + row * w * 3);
    for (size_t col = 0; col < w; ++col) {
      const float d = gl.depth[src * w + col];
      // Nothing drawn there (the far plane): no reading, like a real depth camera.
      view->depth[row * w + col] = d >= 1.0f ? 0.0f : LinearizeDepth(d, near, far);
    }
  }
  view->name = mj_id2name(model, mjOBJ_CAMERA, camera_id);
  view->intrinsics = IntrinsicsFromFovy(model->cam_fovy[camera_id], width_, height_);
  view->world_from_camera = WorldFromCamera(model, data, camera_id);
}

void OffscreenRenderer::RenderMask(const mjModel* model, mjData* data, int camera_id,
                                   const std::vector<std::uint8_t>& body_labels, CameraView* view) {
  Gl& gl = *gl_;
  RenderPass(model, data, camera_id, true);
  const size_t w = static_cast<size_t>(width_), h = static_cast<size_t>(height_);
  view->mask.assign(w * h, 0);
  for (size_t row = 0; row < h; ++row) {
    const unsigned char* src = gl.rgb.data() + (h - 1 - row) * w * 3;  // bottom row first
    for (size_t col = 0; col < w; ++col) {
      const unsigned char* p = src + 3 * col;
      const int segid = p[0] + (p[1] << 8) + (p[2] << 16) - 1;
      if (segid < 0 || segid >= gl.scene.ngeom) continue;
      const mjvGeom& g = gl.scene.geoms[segid];
      if (g.objtype != mjOBJ_GEOM || g.objid < 0 || g.objid >= model->ngeom) continue;
      const size_t body = static_cast<size_t>(model->geom_bodyid[g.objid]);
      if (body < body_labels.size()) view->mask[row * w + col] = body_labels[body];
    }
  }
}

}  // namespace omnid::sim
