#include "capture/renderer.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <numeric>
#include <string>

#define EGL_EGLEXT_PROTOTYPES
#include <EGL/egl.h>
#include <EGL/eglext.h>
#define GL_GLEXT_PROTOTYPES
#include <GL/glcorearb.h>

#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "core/parallel.h"

namespace mavis {
namespace {

std::string EglErrorName(EGLint error) {
  switch (error) {
    case EGL_SUCCESS: return "EGL_SUCCESS";
    case EGL_NOT_INITIALIZED: return "EGL_NOT_INITIALIZED";
    case EGL_BAD_ACCESS: return "EGL_BAD_ACCESS";
    case EGL_BAD_ALLOC: return "EGL_BAD_ALLOC";
    case EGL_BAD_ATTRIBUTE: return "EGL_BAD_ATTRIBUTE";
    case EGL_BAD_CONFIG: return "EGL_BAD_CONFIG";
    case EGL_BAD_CONTEXT: return "EGL_BAD_CONTEXT";
    case EGL_BAD_DISPLAY: return "EGL_BAD_DISPLAY";
    case EGL_BAD_MATCH: return "EGL_BAD_MATCH";
    case EGL_BAD_PARAMETER: return "EGL_BAD_PARAMETER";
    case EGL_BAD_SURFACE: return "EGL_BAD_SURFACE";
    default: return fmt::format("EGL error 0x{:x}", error);
  }
}

[[noreturn]] void ThrowEgl(const std::string& what) {
  throw RenderContextError(fmt::format("EGL: {} failed ({})", what, EglErrorName(eglGetError())));
}

bool HasExtension(const char* list, const char* name) {
  if (list == nullptr) return false;
  const std::string all = std::string(" ") + list + " ";
  return all.find(std::string(" ") + name + " ") != std::string::npos;
}

// Headless display: Mesa's surfaceless platform, else the first EGL device, else the default display.
EGLDisplay OpenDisplay() {
  const char* client = eglQueryString(EGL_NO_DISPLAY, EGL_EXTENSIONS);
  auto get_platform_display =
      reinterpret_cast<PFNEGLGETPLATFORMDISPLAYEXTPROC>(eglGetProcAddress("eglGetPlatformDisplayEXT"));
  std::vector<EGLDisplay> candidates;
  if (get_platform_display != nullptr && HasExtension(client, "EGL_EXT_platform_device")) {
    auto query_devices = reinterpret_cast<PFNEGLQUERYDEVICESEXTPROC>(eglGetProcAddress("eglQueryDevicesEXT"));
    EGLDeviceEXT devices[8];
    EGLint num = 0;
    if (query_devices != nullptr && query_devices(8, devices, &num) && num > 0) {
      for (EGLint i = 0; i < num; ++i) candidates.push_back(get_platform_display(EGL_PLATFORM_DEVICE_EXT, devices[i], nullptr));
    }
  }
  if (get_platform_display != nullptr && HasExtension(client, "EGL_MESA_platform_surfaceless")) {
    candidates.insert(candidates.begin(), get_platform_display(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY, nullptr));
  }
  candidates.push_back(eglGetDisplay(EGL_DEFAULT_DISPLAY));
  for (EGLDisplay d : candidates) {
    EGLint major = 0, minor = 0;
    if (d != EGL_NO_DISPLAY && eglInitialize(d, &major, &minor)) return d;
  }
  ThrowEgl("eglInitialize on every display (surfaceless, device, default)");
}

GLuint CompileShader(GLenum type, const char* source) {
  const GLuint shader = glCreateShader(type);
  glShaderSource(shader, 1, &source, nullptr);
  glCompileShader(shader);
  GLint ok = 0;
  glGetShaderiv(shader, GL_COMPILE_STATUS, &ok);
  if (!ok) {
    char log[4096];
    glGetShaderInfoLog(shader, sizeof(log), nullptr, log);
    throw std::runtime_error(std::string("GL shader compile failed: ") + log);
  }
  return shader;
}

GLuint LinkProgram(const char* vs, const char* fs) {
  const GLuint program = glCreateProgram();
  const GLuint v = CompileShader(GL_VERTEX_SHADER, vs), f = CompileShader(GL_FRAGMENT_SHADER, fs);
  glAttachShader(program, v);
  glAttachShader(program, f);
  glLinkProgram(program);
  glDeleteShader(v);
  glDeleteShader(f);
  GLint ok = 0;
  glGetProgramiv(program, GL_LINK_STATUS, &ok);
  if (!ok) {
    char log[4096];
    glGetProgramInfoLog(program, sizeof(log), nullptr, log);
    throw std::runtime_error(std::string("GL program link failed: ") + log);
  }
  return program;
}

// Camera-frame projection shared by both passes: OpenCV pixel (u, v) with pixel centres at
// integers maps to GL window (u + 0.5, v + 0.5); image row 0 is GL's bottom row, so glReadPixels
// returns rows in image order.
constexpr const char* kSceneVs = R"(#version 330 core
layout(location = 0) in vec3 a_pos;
layout(location = 1) in vec2 a_uv;
uniform mat3 u_R;
uniform vec3 u_t;
uniform vec4 u_proj;
uniform vec2 u_depth;
out vec3 v_world;
out vec2 v_uv;
out float v_z;
void main() {
  vec3 pc = u_R * a_pos + u_t;
  v_world = a_pos;
  v_uv = a_uv;
  v_z = pc.z;
  gl_Position = vec4(u_proj.x * pc.x + u_proj.y * pc.z, u_proj.z * pc.y + u_proj.w * pc.z,
                     u_depth.x * pc.z + u_depth.y, pc.z);
}
)";

constexpr int kMaxLamps = 16;

constexpr const char* kColourFs = R"(#version 330 core
in vec3 v_world;
in vec2 v_uv;
uniform sampler2D u_tex;
uniform vec3 u_eye;
uniform int u_num_lamps;
uniform vec3 u_lamps[16];
uniform float u_power;
uniform float u_ambient;
out vec4 o_colour;
void main() {
  vec3 n = normalize(cross(dFdx(v_world), dFdy(v_world)));
  if (dot(n, u_eye - v_world) < 0.0) n = -n;
  float irradiance = u_ambient;
  for (int i = 0; i < u_num_lamps; ++i) {
    vec3 l = u_lamps[i] - v_world;
    float d2 = max(dot(l, l), 0.04);
    irradiance += u_power * max(dot(n, l), 0.0) * inversesqrt(d2) / d2;
  }
  o_colour = vec4(texture(u_tex, v_uv).rgb * irradiance, 1.0);
}
)";

constexpr const char* kTruthFs = R"(#version 330 core
in float v_z;
uniform isamplerBuffer u_faces;
uniform int u_face_offset;
out vec4 o_truth;
void main() {
  ivec4 f = texelFetch(u_faces, u_face_offset + gl_PrimitiveID);
  o_truth = vec4(v_z, float(f.x), float(f.y), 1.0);
}
)";

constexpr const char* kQuadVs = R"(#version 330 core
void main() {
  vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
  gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
}
)";

constexpr const char* kAccumulateFs = R"(#version 330 core
uniform sampler2D u_src;
uniform float u_weight;
out vec4 o_colour;
void main() { o_colour = texelFetch(u_src, ivec2(gl_FragCoord.xy), 0) * u_weight; }
)";

struct Framebuffer {
  GLuint fbo = 0, colour = 0, depth = 0;
  bool colour_is_texture = false;
};

Framebuffer MakeFramebuffer(int w, int h, GLenum format, int samples, bool with_depth, bool colour_texture) {
  Framebuffer fb;
  glGenFramebuffers(1, &fb.fbo);
  glBindFramebuffer(GL_FRAMEBUFFER, fb.fbo);
  if (colour_texture) {
    glGenTextures(1, &fb.colour);
    glBindTexture(GL_TEXTURE_2D, fb.colour);
    glTexImage2D(GL_TEXTURE_2D, 0, format, w, h, 0, GL_RGBA, GL_FLOAT, nullptr);
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_NEAREST);
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_NEAREST);
    glFramebufferTexture2D(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_TEXTURE_2D, fb.colour, 0);
    fb.colour_is_texture = true;
  } else {
    glGenRenderbuffers(1, &fb.colour);
    glBindRenderbuffer(GL_RENDERBUFFER, fb.colour);
    if (samples > 1) glRenderbufferStorageMultisample(GL_RENDERBUFFER, samples, format, w, h);
    else glRenderbufferStorage(GL_RENDERBUFFER, format, w, h);
    glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_RENDERBUFFER, fb.colour);
  }
  if (with_depth) {
    glGenRenderbuffers(1, &fb.depth);
    glBindRenderbuffer(GL_RENDERBUFFER, fb.depth);
    if (samples > 1) glRenderbufferStorageMultisample(GL_RENDERBUFFER, samples, GL_DEPTH_COMPONENT32F, w, h);
    else glRenderbufferStorage(GL_RENDERBUFFER, GL_DEPTH_COMPONENT32F, w, h);
    glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_RENDERBUFFER, fb.depth);
  }
  const GLenum status = glCheckFramebufferStatus(GL_FRAMEBUFFER);
  if (status != GL_FRAMEBUFFER_COMPLETE) {
    throw RenderContextError(fmt::format("OpenGL: framebuffer {}x{} (format 0x{:x}, {} samples) incomplete: 0x{:x}", w,
                                         h, format, samples, status));
  }
  return fb;
}

void DeleteFramebuffer(Framebuffer& fb) {
  if (fb.fbo) glDeleteFramebuffers(1, &fb.fbo);
  if (fb.colour_is_texture && fb.colour) glDeleteTextures(1, &fb.colour);
  if (!fb.colour_is_texture && fb.colour) glDeleteRenderbuffers(1, &fb.colour);
  if (fb.depth) glDeleteRenderbuffers(1, &fb.depth);
  fb = {};
}

// Sub-pixel offsets (render pixels) of `n` anti-aliasing passes, with zero mean so the average
// image is not shifted: the rotated-grid 4 and the usual 8-sample MSAA patterns (stratified, so
// edges get a good box filter), Roberts' R2 sequence for other counts.
std::vector<Eigen::Vector2d> PassOffsets(std::size_t n) {
  static const std::vector<Eigen::Vector2d> k4 = {{-2, -6}, {6, -2}, {-6, 2}, {2, 6}};
  static const std::vector<Eigen::Vector2d> k8 = {{1, -3}, {-1, 3}, {5, 1}, {-3, -5}, {-5, 5}, {-7, -1}, {3, 7}, {7, -7}};
  std::vector<Eigen::Vector2d> offsets;
  if (n == 4 || n == 8) {
    for (const Eigen::Vector2d& o : n == 4 ? k4 : k8) offsets.push_back(o / 16.0);
  } else {
    constexpr double kG = 1.32471795724474602596;
    for (std::size_t i = 0; i < n; ++i) {
      const double a = 0.5 + i / kG, b = 0.5 + i / (kG * kG);
      offsets.emplace_back(a - std::floor(a) - 0.5, b - std::floor(b) - 0.5);
    }
  }
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  for (const Eigen::Vector2d& o : offsets) mean += o / double(n);
  for (Eigen::Vector2d& o : offsets) o -= mean;
  return offsets;
}

// Draw range of one material: faces sorted by material, so one texture bind per range.
struct MaterialRange {
  GLuint texture = 0;
  GLint first_face = 0;
  GLsizei num_faces = 0;
};

}  // namespace

void RenderOptions::Check() const {
  MAVIS_CHECK_INPUT(aa_passes >= 1 && aa_passes <= 64, "render options: aa_passes must be in 1..64, got {}", aa_passes);
  MAVIS_CHECK_INPUT(msaa_samples >= 1 && msaa_samples <= 16, "render options: msaa_samples must be in 1..16, got {}",
                    msaa_samples);
  MAVIS_CHECK_INPUT(render_scale >= 0.5 && render_scale <= 4, "render options: render_scale must be in 0.5..4, got {}",
                    render_scale);
  MAVIS_CHECK_INPUT(near > 0 && far > near, "render options: need 0 < near < far, got near {} far {}", near, far);
  MAVIS_CHECK_INPUT(ambient >= 0 && lamp_power >= 0 && gain > 0, "render options: ambient, lamp_power >= 0 and gain > 0");
  MAVIS_CHECK_INPUT(lamp_spacing > 0.5, "render options: lamp_spacing must exceed 0.5 m, got {}", lamp_spacing);
  MAVIS_CHECK_INPUT(max_lamps >= 0 && max_lamps <= kMaxLamps, "render options: max_lamps must be in 0..{}, got {}",
                    kMaxLamps, max_lamps);
  MAVIS_CHECK_INPUT(vignetting >= 0 && vignetting < 1, "render options: vignetting must be in [0, 1), got {}", vignetting);
  MAVIS_CHECK_INPUT(full_well > 0 && read_noise >= 0, "render options: full_well > 0 and read_noise >= 0 required");
}

std::vector<Eigen::Vector3d> SiteLamps(const Site& site, double spacing) {
  const Eigen::Vector3d lo = site.bounds_min, hi = site.bounds_max;
  const double z = hi.z() - std::min(0.6, 0.15 * (hi.z() - lo.z()));
  const int nx = std::max(1, static_cast<int>(std::round((hi.x() - lo.x()) / spacing)));
  const int ny = std::max(1, static_cast<int>(std::round((hi.y() - lo.y()) / spacing)));
  std::vector<Eigen::Vector3d> lamps;
  for (int i = 0; i < nx; ++i) {
    for (int j = 0; j < ny; ++j) {
      lamps.emplace_back(lo.x() + (i + 0.5) * (hi.x() - lo.x()) / nx, lo.y() + (j + 0.5) * (hi.y() - lo.y()) / ny, z);
    }
  }
  return lamps;
}

struct Renderer::Impl {
  RenderOptions options;
  Camera camera, render_camera;
  std::vector<Eigen::Vector3d> lamps;
  EGLDisplay display = EGL_NO_DISPLAY;
  EGLContext context = EGL_NO_CONTEXT;
  EGLSurface surface = EGL_NO_SURFACE;
  GLuint vao = 0, vbo_pos = 0, vbo_uv = 0, ibo = 0, face_buffer = 0, face_texture = 0, quad_vao = 0;
  GLuint colour_program = 0, truth_program = 0, accumulate_program = 0;
  std::vector<MaterialRange> ranges;
  // `scene` holds one pass (single-sampled, with depth; or the resolve target of `msaa`).
  Framebuffer msaa, scene, accum, truth;
  int samples = 1;
  std::vector<std::uint8_t> gamma_lut;  // linear signal quantised to 16 bits -> 8 bits with gamma 1/2.2
  std::map<std::string, double> stage_seconds;

  // Adds the time since `since` to `stage` (after the GL pipeline has drained) when profiling.
  using Clock = std::chrono::steady_clock;
  void Lap(const char* stage, Clock::time_point& since, bool gl) {
    if (!options.profile) return;
    if (gl) glFinish();
    const auto now = Clock::now();
    stage_seconds[stage] += std::chrono::duration<double>(now - since).count();
    since = now;
  }
  // Output pixel -> render pixel at 2x2 sub-pixel offsets: averaging them box-filters the
  // render at output resolution, so the lens stage does not alias where the render is denser.
  std::vector<cv::Mat> map_x, map_y;
  cv::Mat vignette;      // CV_32F gain per output pixel

  void MakeCurrent() const {
    if (!eglMakeCurrent(display, surface, surface, context)) ThrowEgl("eglMakeCurrent");
  }

  void CreateContext() {
    display = OpenDisplay();
    if (!eglBindAPI(EGL_OPENGL_API)) ThrowEgl("eglBindAPI(EGL_OPENGL_API)");
    const bool surfaceless = HasExtension(eglQueryString(display, EGL_EXTENSIONS), "EGL_KHR_surfaceless_context");
    const EGLint config_attribs[] = {EGL_SURFACE_TYPE, surfaceless ? 0 : EGL_PBUFFER_BIT, EGL_RENDERABLE_TYPE,
                                     EGL_OPENGL_BIT, EGL_NONE};
    EGLConfig config;
    EGLint num_configs = 0;
    if (!eglChooseConfig(display, config_attribs, &config, 1, &num_configs) || num_configs < 1) {
      ThrowEgl("eglChooseConfig (desktop OpenGL)");
    }
    const EGLint context_attribs[] = {EGL_CONTEXT_MAJOR_VERSION, 3, EGL_CONTEXT_MINOR_VERSION, 3,
                                      EGL_CONTEXT_OPENGL_PROFILE_MASK, EGL_CONTEXT_OPENGL_CORE_PROFILE_BIT, EGL_NONE};
    context = eglCreateContext(display, config, EGL_NO_CONTEXT, context_attribs);
    if (context == EGL_NO_CONTEXT) ThrowEgl("eglCreateContext (OpenGL 3.3 core)");
    if (!surfaceless) {
      const EGLint pbuffer_attribs[] = {EGL_WIDTH, 1, EGL_HEIGHT, 1, EGL_NONE};
      surface = eglCreatePbufferSurface(display, config, pbuffer_attribs);
      if (surface == EGL_NO_SURFACE) ThrowEgl("eglCreatePbufferSurface");
    }
    MakeCurrent();
  }

  void Upload(const Site& site) {
    const SiteMesh& mesh = site.mesh;
    const std::size_t nf = mesh.faces.size();
    MAVIS_CHECK_INPUT(mesh.uv.size() == mesh.vertices.size(), "renderer: mesh has {} vertices but {} uv", mesh.vertices.size(),
                      mesh.uv.size());
    MAVIS_CHECK_INPUT(mesh.face_label.size() == nf && mesh.face_instance.size() == nf && mesh.face_material.size() == nf,
                      "renderer: per-face label/instance/material arrays must have one entry per face ({})", nf);
    std::vector<std::uint32_t> order(nf);
    std::iota(order.begin(), order.end(), 0u);
    std::stable_sort(order.begin(), order.end(),
                     [&](std::uint32_t a, std::uint32_t b) { return mesh.face_material[a] < mesh.face_material[b]; });
    std::vector<std::uint32_t> indices(3 * nf);
    std::vector<GLint> face_data(2 * nf);
    for (std::size_t k = 0; k < nf; ++k) {
      const auto& f = mesh.faces[order[k]];
      for (int c = 0; c < 3; ++c) {
        MAVIS_CHECK_INPUT(f[c] >= 0 && static_cast<std::size_t>(f[c]) < mesh.vertices.size(),
                          "renderer: face {} has vertex index {} out of range", order[k], f[c]);
        indices[3 * k + c] = static_cast<std::uint32_t>(f[c]);
      }
      face_data[2 * k] = mesh.face_instance[order[k]];
      face_data[2 * k + 1] = mesh.face_label[order[k]];
    }
    glGenVertexArrays(1, &vao);
    glBindVertexArray(vao);
    glGenBuffers(1, &vbo_pos);
    glBindBuffer(GL_ARRAY_BUFFER, vbo_pos);
    glBufferData(GL_ARRAY_BUFFER, mesh.vertices.size() * sizeof(Eigen::Vector3f), mesh.vertices.data(), GL_STATIC_DRAW);
    glVertexAttribPointer(0, 3, GL_FLOAT, GL_FALSE, sizeof(Eigen::Vector3f), nullptr);
    glEnableVertexAttribArray(0);
    glGenBuffers(1, &vbo_uv);
    glBindBuffer(GL_ARRAY_BUFFER, vbo_uv);
    glBufferData(GL_ARRAY_BUFFER, mesh.uv.size() * sizeof(Eigen::Vector2f), mesh.uv.data(), GL_STATIC_DRAW);
    glVertexAttribPointer(1, 2, GL_FLOAT, GL_FALSE, sizeof(Eigen::Vector2f), nullptr);
    glEnableVertexAttribArray(1);
    glGenBuffers(1, &ibo);
    glBindBuffer(GL_ELEMENT_ARRAY_BUFFER, ibo);
    glBufferData(GL_ELEMENT_ARRAY_BUFFER, indices.size() * sizeof(std::uint32_t), indices.data(), GL_STATIC_DRAW);
    glBindVertexArray(0);

    glGenBuffers(1, &face_buffer);
    glBindBuffer(GL_TEXTURE_BUFFER, face_buffer);
    glBufferData(GL_TEXTURE_BUFFER, std::max<std::size_t>(1, face_data.size()) * sizeof(GLint), face_data.data(),
                 GL_STATIC_DRAW);
    glGenTextures(1, &face_texture);
    glBindTexture(GL_TEXTURE_BUFFER, face_texture);
    glTexBuffer(GL_TEXTURE_BUFFER, GL_RG32I, face_buffer);

    // One mip-mapped, repeating sRGB texture per material (sampling returns linear albedo).
    std::vector<GLuint> textures(site.materials.size(), 0);
    for (std::size_t m = 0; m < site.materials.size(); ++m) {
      cv::Mat tex = site.materials[m].texture;
      MAVIS_CHECK_INPUT(!tex.empty() && tex.type() == CV_8UC3, "renderer: material '{}' needs a CV_8UC3 texture",
                        site.materials[m].name);
      if (!tex.isContinuous()) tex = tex.clone();
      glGenTextures(1, &textures[m]);
      glBindTexture(GL_TEXTURE_2D, textures[m]);
      glPixelStorei(GL_UNPACK_ALIGNMENT, 1);
      glTexImage2D(GL_TEXTURE_2D, 0, GL_SRGB8, tex.cols, tex.rows, 0, GL_BGR, GL_UNSIGNED_BYTE, tex.data);
      glGenerateMipmap(GL_TEXTURE_2D);
      glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_S, GL_REPEAT);
      glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_T, GL_REPEAT);
      glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_LINEAR_MIPMAP_LINEAR);
      glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_LINEAR);
    }
    for (std::size_t k = 0; k < nf;) {
      const std::uint16_t m = mesh.face_material[order[k]];
      MAVIS_CHECK_INPUT(m < textures.size(), "renderer: face {} uses material {} but the site has {}", order[k], m,
                        textures.size());
      std::size_t end = k;
      while (end < nf && mesh.face_material[order[end]] == m) ++end;
      ranges.push_back({textures[m], static_cast<GLint>(k), static_cast<GLsizei>(end - k)});
      k = end;
    }
    glGenVertexArrays(1, &quad_vao);
  }

  // The undistorted pinhole camera whose image covers every output ray, and the lens map.
  void SetUpCameras() {
    const double sx = options.render_scale * camera.fx(), sy = options.render_scale * camera.fy();
    double xmin = 1e9, xmax = -1e9, ymin = 1e9, ymax = -1e9;
    auto extend = [&](double u, double v) {
      const Eigen::Vector3d ray = camera.CamFromImg({u, v});
      xmin = std::min(xmin, ray.x()), xmax = std::max(xmax, ray.x());
      ymin = std::min(ymin, ray.y()), ymax = std::max(ymax, ray.y());
    };
    for (int u = 0; u < camera.width; ++u) extend(u - 0.5, -0.5), extend(u - 0.5, camera.height - 0.5);
    for (int v = 0; v < camera.height; ++v) extend(-0.5, v - 0.5), extend(camera.width - 0.5, v - 0.5);
    constexpr int kMargin = 3;
    const int w = static_cast<int>(std::ceil((xmax - xmin) * sx)) + 2 * kMargin;
    const int h = static_cast<int>(std::ceil((ymax - ymin) * sy)) + 2 * kMargin;
    GLint max_size = 0;
    glGetIntegerv(GL_MAX_RENDERBUFFER_SIZE, &max_size);
    MAVIS_CHECK_INPUT(w <= max_size && h <= max_size,
                      "renderer: the undistorted render of this camera would be {}x{} (GL limit {}): lower "
                      "render_scale or the distortion",
                      w, h, max_size);
    render_camera = Camera::Pinhole(w, h, sx, sy, -xmin * sx + kMargin, -ymin * sy + kMargin);
    constexpr double kOffsets[4][2] = {{-0.25, -0.25}, {0.25, -0.25}, {-0.25, 0.25}, {0.25, 0.25}};
    map_x.assign(5, cv::Mat());
    map_y.assign(5, cv::Mat());
    for (int k = 0; k < 5; ++k) {
      map_x[k].create(camera.height, camera.width, CV_32F);
      map_y[k].create(camera.height, camera.width, CV_32F);
    }
    vignette.create(camera.height, camera.width, CV_32F);
    const double corner2 = std::pow(camera.width / (2 * camera.fx()), 2) + std::pow(camera.height / (2 * camera.fy()), 2);
    ParallelFor(camera.height, [&](std::size_t begin, std::size_t end) {
      for (std::size_t v = begin; v < end; ++v) {
        for (int u = 0; u < camera.width; ++u) {
          for (int k = 0; k < 5; ++k) {  // 4 sub-pixel samples, then the pixel centre (ground truth)
            const double du = k < 4 ? kOffsets[k][0] : 0.0, dv = k < 4 ? kOffsets[k][1] : 0.0;
            const Eigen::Vector3d sub = camera.CamFromImg({u + du, v + dv});
            map_x[k].at<float>(v, u) = static_cast<float>(sx * sub.x() + render_camera.cx());
            map_y[k].at<float>(v, u) = static_cast<float>(sy * sub.y() + render_camera.cy());
          }
          const Eigen::Vector3d ray = camera.CamFromImg({double(u), double(v)});
          const double r2 = ray.head<2>().squaredNorm() / corner2;
          vignette.at<float>(v, u) = static_cast<float>(1.0 - options.vignetting * std::min(1.0, r2));
        }
      }
    }, 16);
  }

  // `jitter`: sub-pixel offset of this pass, render pixels.
  void SetCamera(GLuint program, const Rigid3d& cam_from_world, const Eigen::Vector2d& jitter = {0, 0}) const {
    const Eigen::Matrix3f r = cam_from_world.rotation.toRotationMatrix().cast<float>();
    const Eigen::Vector3f t = cam_from_world.translation.cast<float>();
    glUniformMatrix3fv(glGetUniformLocation(program, "u_R"), 1, GL_FALSE, r.data());
    glUniform3fv(glGetUniformLocation(program, "u_t"), 1, t.data());
    const double w = render_camera.width, h = render_camera.height;
    glUniform4f(glGetUniformLocation(program, "u_proj"), float(2 * render_camera.fx() / w),
                float(2 * (render_camera.cx() + jitter.x() + 0.5) / w - 1), float(2 * render_camera.fy() / h),
                float(2 * (render_camera.cy() + jitter.y() + 0.5) / h - 1));
    const double n = options.near, f = options.far;
    glUniform2f(glGetUniformLocation(program, "u_depth"), float((f + n) / (f - n)), float(-2 * f * n / (f - n)));
  }

  // One pass into `scene`.
  void DrawColour(const Rigid3d& cam_from_world, const std::vector<Eigen::Vector3f>& lamp_list,
                  const Eigen::Vector2d& jitter = {0, 0}) {
    glBindFramebuffer(GL_FRAMEBUFFER, samples > 1 ? msaa.fbo : scene.fbo);
    glViewport(0, 0, render_camera.width, render_camera.height);
    glDisable(GL_BLEND);
    glEnable(GL_DEPTH_TEST);
    glDepthFunc(GL_LESS);
    glDisable(GL_CULL_FACE);
    if (samples > 1) glEnable(GL_MULTISAMPLE);
    glClearColor(0, 0, 0, 1);
    glClear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);
    glUseProgram(colour_program);
    SetCamera(colour_program, cam_from_world, jitter);
    const Eigen::Vector3f eye = cam_from_world.Inverse().translation.cast<float>();
    glUniform3fv(glGetUniformLocation(colour_program, "u_eye"), 1, eye.data());
    glUniform1i(glGetUniformLocation(colour_program, "u_num_lamps"), static_cast<GLint>(lamp_list.size()));
    if (!lamp_list.empty()) {
      glUniform3fv(glGetUniformLocation(colour_program, "u_lamps"), static_cast<GLsizei>(lamp_list.size()),
                   lamp_list.front().data());
    }
    glUniform1f(glGetUniformLocation(colour_program, "u_power"), float(options.lamp_power));
    glUniform1f(glGetUniformLocation(colour_program, "u_ambient"), float(options.ambient));
    glUniform1i(glGetUniformLocation(colour_program, "u_tex"), 0);
    glActiveTexture(GL_TEXTURE0);
    glBindVertexArray(vao);
    for (const MaterialRange& r : ranges) {
      glBindTexture(GL_TEXTURE_2D, r.texture);
      glDrawElements(GL_TRIANGLES, 3 * r.num_faces, GL_UNSIGNED_INT,
                     reinterpret_cast<const void*>(static_cast<std::uintptr_t>(3 * r.first_face) * sizeof(std::uint32_t)));
    }
    if (samples == 1) return;
    // Resolve the samples into a plain texture.
    glBindFramebuffer(GL_READ_FRAMEBUFFER, msaa.fbo);
    glBindFramebuffer(GL_DRAW_FRAMEBUFFER, scene.fbo);
    glBlitFramebuffer(0, 0, render_camera.width, render_camera.height, 0, 0, render_camera.width, render_camera.height,
                      GL_COLOR_BUFFER_BIT, GL_NEAREST);
  }

  std::vector<Eigen::Vector3f> NearestLamps(const Eigen::Vector3d& eye) const {
    std::vector<Eigen::Vector3d> sorted = lamps;
    std::sort(sorted.begin(), sorted.end(), [&](const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
      return (a - eye).squaredNorm() < (b - eye).squaredNorm();
    });
    sorted.resize(std::min<std::size_t>(sorted.size(), options.max_lamps));
    std::vector<Eigen::Vector3f> out;
    for (const auto& l : sorted) out.push_back(l.cast<float>());
    return out;
  }

  cv::Mat ReadColour(GLuint fbo) const {
    cv::Mat out(render_camera.height, render_camera.width, CV_32FC3);
    glBindFramebuffer(GL_READ_FRAMEBUFFER, fbo);
    glPixelStorei(GL_PACK_ALIGNMENT, 4);
    glReadPixels(0, 0, out.cols, out.rows, GL_BGR, GL_FLOAT, out.data);
    return out;
  }
};

Renderer::Renderer(const Site& site, const Camera& camera, const RenderOptions& options) : impl_(new Impl) {
  options.Check();
  camera.Check("renderer camera");
  impl_->options = options;
  impl_->camera = camera;
  impl_->lamps = SiteLamps(site, options.lamp_spacing);
  impl_->CreateContext();
  Impl& m = *impl_;
  m.colour_program = LinkProgram(kSceneVs, kColourFs);
  m.truth_program = LinkProgram(kSceneVs, kTruthFs);
  m.accumulate_program = LinkProgram(kQuadVs, kAccumulateFs);
  m.Upload(site);
  m.SetUpCameras();
  GLint max_samples = 1;
  glGetIntegerv(GL_MAX_SAMPLES, &max_samples);
  m.samples = std::max(1, std::min(options.msaa_samples, static_cast<int>(max_samples)));
  const int w = m.render_camera.width, h = m.render_camera.height;
  if (m.samples > 1) m.msaa = MakeFramebuffer(w, h, GL_RGBA16F, m.samples, true, false);
  m.scene = MakeFramebuffer(w, h, GL_RGBA16F, 1, m.samples == 1, true);
  m.gamma_lut.resize(65536);
  for (int i = 0; i < 65536; ++i) m.gamma_lut[i] = cv::saturate_cast<std::uint8_t>(255.0 * std::pow(i / 65535.0, 1 / 2.2));
  m.accum = MakeFramebuffer(w, h, GL_RGBA32F, 1, false, true);
  m.truth = MakeFramebuffer(w, h, GL_RGBA32F, 1, true, true);
  if (glGetError() != GL_NO_ERROR) throw RenderContextError("OpenGL: error while setting up the renderer");
}

Renderer::~Renderer() {
  Impl& m = *impl_;
  if (m.context == EGL_NO_CONTEXT) return;
  if (eglMakeCurrent(m.display, m.surface, m.surface, m.context)) {
    DeleteFramebuffer(m.msaa);
    DeleteFramebuffer(m.scene);
    DeleteFramebuffer(m.accum);
    DeleteFramebuffer(m.truth);
    for (const auto& r : m.ranges) glDeleteTextures(1, &r.texture);
    const GLuint buffers[] = {m.vbo_pos, m.vbo_uv, m.ibo, m.face_buffer};
    glDeleteBuffers(4, buffers);
    glDeleteTextures(1, &m.face_texture);
    glDeleteVertexArrays(1, &m.vao);
    glDeleteVertexArrays(1, &m.quad_vao);
    glDeleteProgram(m.colour_program);
    glDeleteProgram(m.truth_program);
    glDeleteProgram(m.accumulate_program);
  }
  eglMakeCurrent(m.display, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
  if (m.surface != EGL_NO_SURFACE) eglDestroySurface(m.display, m.surface);
  eglDestroyContext(m.display, m.context);
}

const Camera& Renderer::camera() const { return impl_->camera; }
const Camera& Renderer::RenderCamera() const { return impl_->render_camera; }

std::map<std::string, double> Renderer::StageSeconds() const { return impl_->stage_seconds; }

std::string Renderer::Description() const {
  impl_->MakeCurrent();
  const auto* vendor = reinterpret_cast<const char*>(glGetString(GL_VENDOR));
  const auto* renderer = reinterpret_cast<const char*>(glGetString(GL_RENDERER));
  const auto* version = reinterpret_cast<const char*>(glGetString(GL_VERSION));
  return fmt::format("{} / {} / {}", vendor ? vendor : "?", renderer ? renderer : "?", version ? version : "?");
}

cv::Mat Renderer::RenderRadiance(const Rigid3d& cam_from_world) {
  Impl& m = *impl_;
  m.MakeCurrent();
  m.DrawColour(cam_from_world, m.NearestLamps(cam_from_world.Inverse().translation));
  return m.ReadColour(m.scene.fbo);
}

cv::Mat Renderer::RenderImage(const std::vector<Rigid3d>& cam_from_world_subframes, std::uint64_t seed) {
  Impl& m = *impl_;
  MAVIS_CHECK_INPUT(!cam_from_world_subframes.empty(), "renderer: no sub-frame poses");
  m.MakeCurrent();
  auto lap_start = Impl::Clock::now();
  const std::size_t n = cam_from_world_subframes.size();
  const auto lamp_list = m.NearestLamps(cam_from_world_subframes[n / 2].Inverse().translation);
  const int w = m.render_camera.width, h = m.render_camera.height;
  // Every pose the same number of times, at least aa_passes passes in all.
  const std::size_t passes = n * ((m.options.aa_passes + n - 1) / n);
  const std::vector<Eigen::Vector2d> jitter = PassOffsets(passes);
  glBindFramebuffer(GL_FRAMEBUFFER, m.accum.fbo);
  glClearColor(0, 0, 0, 0);
  glClear(GL_COLOR_BUFFER_BIT);
  for (std::size_t i = 0; i < passes; ++i) {
    m.DrawColour(cam_from_world_subframes[i % n], lamp_list, jitter[i]);
    // Add this pass into the exposure.
    glBindFramebuffer(GL_FRAMEBUFFER, m.accum.fbo);
    glViewport(0, 0, w, h);
    glDisable(GL_DEPTH_TEST);
    glEnable(GL_BLEND);
    glBlendFunc(GL_ONE, GL_ONE);
    glUseProgram(m.accumulate_program);
    glActiveTexture(GL_TEXTURE0);
    glBindTexture(GL_TEXTURE_2D, m.scene.colour);
    glUniform1i(glGetUniformLocation(m.accumulate_program, "u_src"), 0);
    glUniform1f(glGetUniformLocation(m.accumulate_program, "u_weight"), 1.0f / passes);
    glBindVertexArray(m.quad_vao);
    glDrawArrays(GL_TRIANGLES, 0, 3);
    glDisable(GL_BLEND);
  }
  m.Lap("draw", lap_start, true);
  const cv::Mat radiance = m.ReadColour(m.accum.fbo);
  if (glGetError() != GL_NO_ERROR) throw std::runtime_error("OpenGL error while rendering a frame");
  m.Lap("readback", lap_start, false);

  // Lens (the mean of 4 sub-pixel remaps), vignetting, sensor noise in linear signal (shot and read
  // noise together: σ² = s / full_well + read²), then gamma and 8 bits; in bands of rows, each with
  // its own noise stream so the image does not depend on the threads.
  const int ow = m.camera.width, oh = m.camera.height;
  cv::Mat out(oh, ow, CV_8UC3);
  const float gain = static_cast<float>(m.options.gain), inv_well = static_cast<float>(1.0 / m.options.full_well);
  const float read2 = static_cast<float>(std::pow(m.options.read_noise / 255.0, 2));
  constexpr int kBand = 16;
  ParallelFor((oh + kBand - 1) / kBand, [&](std::size_t begin, std::size_t end) {
    cv::Mat sample, lens, noise(1, 3 * ow, CV_32F);
    for (std::size_t band = begin; band < end; ++band) {
      const cv::Range rows(static_cast<int>(band) * kBand, std::min(oh, static_cast<int>(band + 1) * kBand));
      lens = cv::Mat::zeros(rows.size(), ow, CV_32FC3);
      for (int k = 0; k < 4; ++k) {
        cv::remap(radiance, sample, m.map_x[k].rowRange(rows), m.map_y[k].rowRange(rows), cv::INTER_LINEAR,
                  cv::BORDER_REPLICATE);
        lens += sample;
      }
      cv::RNG rng((seed + 0x9e3779b97f4a7c15ull * (band + 1)) ^ 0xbf58476d1ce4e5b9ull);
      for (int v = rows.start; v < rows.end; ++v) {
        const float* src = lens.ptr<float>(v - rows.start);
        const float* vig = m.vignette.ptr<float>(v);
        std::uint8_t* dst = out.ptr<std::uint8_t>(v);
        if (m.options.noise) rng.fill(noise, cv::RNG::NORMAL, 0.0, 1.0);
        const float* z = noise.ptr<float>();
        for (int i = 0; i < 3 * ow; ++i) {
          float s = std::clamp(0.25f * src[i] * vig[i / 3] * gain, 0.0f, 1.0f);
          if (m.options.noise) s = std::clamp(s + z[i] * std::sqrt(s * inv_well + read2), 0.0f, 1.0f);
          dst[i] = m.gamma_lut[static_cast<int>(s * 65535.0f + 0.5f)];
        }
      }
    }
  }, 1);
  m.Lap("lens_sensor", lap_start, false);
  return out;
}

GroundTruthImages Renderer::RenderGroundTruth(const Rigid3d& cam_from_world) {
  Impl& m = *impl_;
  m.MakeCurrent();
  auto lap_start = Impl::Clock::now();
  glBindFramebuffer(GL_FRAMEBUFFER, m.truth.fbo);
  glViewport(0, 0, m.render_camera.width, m.render_camera.height);
  glDisable(GL_BLEND);
  glEnable(GL_DEPTH_TEST);
  glClearColor(0, -1, 0, 0);
  glClear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);
  glUseProgram(m.truth_program);
  m.SetCamera(m.truth_program, cam_from_world);
  glActiveTexture(GL_TEXTURE1);
  glBindTexture(GL_TEXTURE_BUFFER, m.face_texture);
  glUniform1i(glGetUniformLocation(m.truth_program, "u_faces"), 1);
  glBindVertexArray(m.vao);
  for (const MaterialRange& r : m.ranges) {
    glUniform1i(glGetUniformLocation(m.truth_program, "u_face_offset"), r.first_face);
    glDrawElements(GL_TRIANGLES, 3 * r.num_faces, GL_UNSIGNED_INT,
                   reinterpret_cast<const void*>(static_cast<std::uintptr_t>(3 * r.first_face) * sizeof(std::uint32_t)));
  }
  cv::Mat raw(m.render_camera.height, m.render_camera.width, CV_32FC3);
  glBindFramebuffer(GL_READ_FRAMEBUFFER, m.truth.fbo);
  glReadPixels(0, 0, raw.cols, raw.rows, GL_RGB, GL_FLOAT, raw.data);
  glActiveTexture(GL_TEXTURE0);
  cv::Mat lens;
  cv::remap(raw, lens, m.map_x[4], m.map_y[4], cv::INTER_NEAREST, cv::BORDER_REPLICATE);
  std::vector<cv::Mat> ch;
  cv::split(lens, ch);
  GroundTruthImages out;
  out.depth = ch[0];
  ch[1].convertTo(out.instance, CV_32S);
  ch[2].convertTo(out.label, CV_8U);
  m.Lap("ground_truth", lap_start, false);
  return out;
}

double BlurLengthPx(const Camera& camera, const cv::Mat& depth, const std::vector<Rigid3d>& cam_from_world_subframes,
                    int stride) {
  MAVIS_CHECK_INPUT(depth.type() == CV_32F && depth.rows == camera.height && depth.cols == camera.width,
                    "blur length: depth must be CV_32F {}x{}", camera.width, camera.height);
  const std::size_t n = cam_from_world_subframes.size();
  if (n < 2) return 0.0;
  const Rigid3d world_from_mid = cam_from_world_subframes[n / 2].Inverse();
  double worst = 0.0;
  for (int v = stride / 2; v < camera.height; v += stride) {
    for (int u = stride / 2; u < camera.width; u += stride) {
      const float z = depth.at<float>(v, u);
      if (!(z > 0)) continue;
      const Eigen::Vector3d x_in_world = world_from_mid * (camera.CamFromImg({double(u), double(v)}) * z);
      double length = 0.0;
      Eigen::Vector2d previous;
      bool ok = true;
      for (std::size_t k = 0; k < n && ok; ++k) {
        const Eigen::Vector3d x_in_cam = cam_from_world_subframes[k] * x_in_world;
        if (x_in_cam.z() <= 1e-3) { ok = false; break; }
        const Eigen::Vector2d px = camera.ImgFromCam(x_in_cam);
        if (k > 0) length += (px - previous).norm();
        previous = px;
      }
      if (ok) worst = std::max(worst, length);
    }
  }
  return worst;
}

}  // namespace mavis
