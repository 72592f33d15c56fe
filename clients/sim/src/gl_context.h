// A headless OpenGL context for MuJoCo's renderer: OSMesa (CPU, the default) or EGL (GPU).
// The backend is chosen once per process, because MuJoCo resolves GL functions through whichever
// of eglGetProcAddress / OSMesaGetProcAddress is visible: both libraries are loaded at run time
// (dlopen, RTLD_GLOBAL), never both, and nothing links against either.
#pragma once

#include <memory>
#include <string>

namespace omnid::sim {

enum class GlBackend { kOsMesa, kEgl };

/// Loads the backend on first use. OMNID_SIM_GL=osmesa|egl chooses; unset means EGL when an
/// NVIDIA device node (/dev/nvidia0) exists, OSMesa otherwise. Returns "" or why it failed.
const std::string& LoadGlBackend();
GlBackend ActiveGlBackend();

/// One context, current on the calling thread after Create and MakeCurrent.
class GlContext {
 public:
  virtual ~GlContext() = default;
  static std::unique_ptr<GlContext> Create(int width, int height, std::string* error);
  virtual bool MakeCurrent() = 0;
};

}  // namespace omnid::sim
