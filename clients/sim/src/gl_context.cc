#include "gl_context.h"

#include <GL/osmesa.h>
#include <dlfcn.h>
#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <mutex>
#include <vector>
#if OMNID_SIM_WITH_EGL
#include <EGL/egl.h>
#include <EGL/eglext.h>
#endif

namespace omnid::sim {
namespace {

struct Loaded {
  GlBackend backend = GlBackend::kOsMesa;
  std::string error;
  void* library = nullptr;
  // OSMesa
  OSMesaContext (*osmesa_create)(GLenum, GLint, GLint, GLint, OSMesaContext) = nullptr;
  GLboolean (*osmesa_make_current)(OSMesaContext, void*, GLenum, GLsizei, GLsizei) = nullptr;
  void (*osmesa_destroy)(OSMesaContext) = nullptr;
#if OMNID_SIM_WITH_EGL
  EGLDisplay display = EGL_NO_DISPLAY;
  EGLConfig config = nullptr;
  PFNEGLCREATECONTEXTPROC create_context = nullptr;
  PFNEGLMAKECURRENTPROC make_current = nullptr;
  PFNEGLDESTROYCONTEXTPROC destroy_context = nullptr;
#endif
};

template <typename F>
bool Resolve(void* lib, const char* name, F* out) {
  *out = reinterpret_cast<F>(dlsym(lib, name));
  return *out != nullptr;
}

void LoadOsMesa(Loaded* s) {
  s->backend = GlBackend::kOsMesa;
  for (const char* name : {"libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so"}) {
    s->library = dlopen(name, RTLD_NOW | RTLD_GLOBAL);
    if (s->library) break;
  }
  if (!s->library) {
    s->error = "OSMesa not found (install libosmesa6)";
    return;
  }
  if (!Resolve(s->library, "OSMesaCreateContextExt", &s->osmesa_create) ||
      !Resolve(s->library, "OSMesaMakeCurrent", &s->osmesa_make_current) ||
      !Resolve(s->library, "OSMesaDestroyContext", &s->osmesa_destroy))
    s->error = "libOSMesa lacks the OSMesa entry points";
}

#if OMNID_SIM_WITH_EGL
// OMNID_SIM_EGL_DEVICE picks a device; otherwise the first that is not a software renderer.
// Returns -1 with *error set when the variable names no device.
int ChooseDevice(EGLDeviceEXT* devices, EGLint n, PFNEGLQUERYDEVICESTRINGEXTPROC query_string,
                 std::string* error) {
  if (const char* want = std::getenv("OMNID_SIM_EGL_DEVICE")) {
    const int chosen = std::atoi(want);
    if (chosen < 0 || chosen >= n) {
      *error = "OMNID_SIM_EGL_DEVICE=" + std::string(want) + " but EGL has " + std::to_string(n) +
               " devices";
      return -1;
    }
    return chosen;
  }
  for (int i = 0; i < n; ++i) {
    const char* ext = query_string ? query_string(devices[i], EGL_EXTENSIONS) : nullptr;
    if (!ext || !std::strstr(ext, "EGL_MESA_device_software")) return i;
  }
  return 0;  // only software devices: still a working context
}

void LoadEgl(Loaded* s) {
  s->backend = GlBackend::kEgl;
  s->library = dlopen("libEGL.so.1", RTLD_NOW | RTLD_GLOBAL);
  if (!s->library) {
    s->error = "libEGL.so.1 not found (install libegl1)";
    return;
  }
  PFNEGLGETPROCADDRESSPROC get_proc = nullptr;
  PFNEGLINITIALIZEPROC initialize = nullptr;
  PFNEGLCHOOSECONFIGPROC choose_config = nullptr;
  PFNEGLBINDAPIPROC bind_api = nullptr;
  if (!Resolve(s->library, "eglGetProcAddress", &get_proc) ||
      !Resolve(s->library, "eglInitialize", &initialize) ||
      !Resolve(s->library, "eglChooseConfig", &choose_config) ||
      !Resolve(s->library, "eglBindAPI", &bind_api) ||
      !Resolve(s->library, "eglCreateContext", &s->create_context) ||
      !Resolve(s->library, "eglMakeCurrent", &s->make_current) ||
      !Resolve(s->library, "eglDestroyContext", &s->destroy_context)) {
    s->error = "libEGL lacks core entry points";
    return;
  }
  auto query_devices = reinterpret_cast<PFNEGLQUERYDEVICESEXTPROC>(get_proc("eglQueryDevicesEXT"));
  auto query_device_string =
      reinterpret_cast<PFNEGLQUERYDEVICESTRINGEXTPROC>(get_proc("eglQueryDeviceStringEXT"));
  auto platform_display =
      reinterpret_cast<PFNEGLGETPLATFORMDISPLAYEXTPROC>(get_proc("eglGetPlatformDisplayEXT"));
  if (!query_devices || !platform_display) {
    s->error = "EGL lacks EGL_EXT_device_enumeration / EGL_EXT_platform_device";
    return;
  }
  EGLDeviceEXT devices[16];
  EGLint n = 0;
  if (!query_devices(16, devices, &n) || n == 0) {
    s->error = "EGL reports no devices";
    return;
  }
  const int chosen = ChooseDevice(devices, n, query_device_string, &s->error);
  if (chosen < 0) return;
  s->display = platform_display(EGL_PLATFORM_DEVICE_EXT, devices[chosen], nullptr);
  EGLint major = 0, minor = 0;
  if (s->display == EGL_NO_DISPLAY || !initialize(s->display, &major, &minor)) {
    s->error = "eglInitialize failed on device " + std::to_string(chosen);
    return;
  }
  // clang-format off
  const EGLint attributes[] = {EGL_SURFACE_TYPE, EGL_PBUFFER_BIT, EGL_RED_SIZE, 8,
                               EGL_GREEN_SIZE, 8, EGL_BLUE_SIZE, 8, EGL_ALPHA_SIZE, 8,
                               EGL_DEPTH_SIZE, 24, EGL_RENDERABLE_TYPE, EGL_OPENGL_BIT, EGL_NONE};
  // clang-format on
  EGLint configs = 0;
  if (!choose_config(s->display, attributes, &s->config, 1, &configs) || configs < 1) {
    s->error = "no EGL config with RGBA8 and 24-bit depth";
    return;
  }
  if (!bind_api(EGL_OPENGL_API)) s->error = "eglBindAPI(EGL_OPENGL_API) failed";
}
#endif

Loaded& State() {
  static Loaded state;
  static std::once_flag once;
  std::call_once(once, [] {
    const char* want = std::getenv("OMNID_SIM_GL");
    std::string choice = want ? want : "";
    if (choice.empty()) choice = access("/dev/nvidia0", F_OK) == 0 ? "egl" : "osmesa";
    if (choice == "osmesa") {
      LoadOsMesa(&state);
    } else if (choice == "egl") {
#if OMNID_SIM_WITH_EGL
      LoadEgl(&state);
#else
      if (want) state.error = "omnid-sim was built without EGL (OMNID_SIM_EGL=OFF)";
      else LoadOsMesa(&state);
#endif
    } else {
      state.error = "OMNID_SIM_GL must be osmesa or egl, got '" + choice + "'";
    }
  });
  return state;
}

class OsMesaContext final : public GlContext {
 public:
  OsMesaContext(OSMesaContext c, int w, int h)
      : context_(c), width_(w), height_(h), buffer_(size_t(w) * h * 4) {}
  ~OsMesaContext() override { State().osmesa_destroy(context_); }
  bool MakeCurrent() override {
    return State().osmesa_make_current(context_, buffer_.data(), GL_UNSIGNED_BYTE, width_, height_);
  }

 private:
  OSMesaContext context_;
  int width_, height_;
  std::vector<unsigned char> buffer_;  // OSMesa's window buffer; MuJoCo renders to its own FBO
};

#if OMNID_SIM_WITH_EGL
class EglContext final : public GlContext {
 public:
  explicit EglContext(EGLContext c) : context_(c) {}
  ~EglContext() override {
    State().make_current(State().display, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
    State().destroy_context(State().display, context_);
  }
  bool MakeCurrent() override {  // surfaceless (EGL_KHR_surfaceless_context)
    return State().make_current(State().display, EGL_NO_SURFACE, EGL_NO_SURFACE, context_);
  }

 private:
  EGLContext context_;
};
#endif

}  // namespace

const std::string& LoadGlBackend() {
  return State().error;
}

GlBackend ActiveGlBackend() {
  return State().backend;
}

std::unique_ptr<GlContext> GlContext::Create(int width, int height, std::string* error) {
  Loaded& s = State();
  if (!s.error.empty()) {
    *error = s.error;
    return nullptr;
  }
  std::unique_ptr<GlContext> context;
  if (s.backend == GlBackend::kOsMesa) {
    OSMesaContext c = s.osmesa_create(OSMESA_RGBA, 24, 8, 0, nullptr);
    if (!c) {
      *error = "OSMesaCreateContextExt failed";
      return nullptr;
    }
    context = std::make_unique<OsMesaContext>(c, width, height);
  } else {
#if OMNID_SIM_WITH_EGL
    EGLContext c = s.create_context(s.display, s.config, EGL_NO_CONTEXT, nullptr);
    if (c == EGL_NO_CONTEXT) {
      *error = "eglCreateContext failed";
      return nullptr;
    }
    context = std::make_unique<EglContext>(c);
#endif
  }
  if (!context || !context->MakeCurrent()) {
    *error = "cannot make the GL context current";
    return nullptr;
  }
  return context;
}

}  // namespace omnid::sim
