#include "insightmap/spatial/renderer.hpp"

#include "insightmap/foundation/parallel.hpp"

#include <embree3/rtcore.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace insightmap::spatial {

namespace {

// Embree reports errors through a callback; keep the last message per device to add to exceptions.
struct ErrorSink {
  std::string last;
};

void on_embree_error(void* user, RTCError code, const char* str) {
  auto* sink = static_cast<ErrorSink*>(user);
  sink->last = "Embree error " + std::to_string(static_cast<int>(code)) + ": " + (str ? str : "(no message)");
}

thread_local ErrorSink g_sink;  // only used while constructing a RayCaster on this thread

RTCScene as_scene(void* p) { return static_cast<RTCScene>(p); }

void check(RTCDevice device, const char* what) {
  const RTCError e = rtcGetDeviceError(device);
  if (e != RTC_ERROR_NONE) {
    throw std::runtime_error(std::string("RayCaster: ") + what + " failed: " +
                             (g_sink.last.empty() ? "Embree error " + std::to_string(static_cast<int>(e)) : g_sink.last));
  }
}

void init_ray(RTCRay& r, const Eigen::Vector3f& o, const Eigen::Vector3f& d, float tnear, float tfar) {
  r.org_x = o.x();
  r.org_y = o.y();
  r.org_z = o.z();
  r.dir_x = d.x();
  r.dir_y = d.y();
  r.dir_z = d.z();
  r.tnear = tnear;
  r.tfar = tfar;
  r.time = 0.0f;
  r.mask = 0xFFFFFFFFu;
  r.id = 0;
  r.flags = 0;
}

}  // namespace

void RendererConfig::validate() const {
  if (threads < 0) throw std::invalid_argument("renderer threads " + std::to_string(threads) + " must be >= 0");
  if (!(near_m >= 0.0f) || !(far_m > near_m)) {
    throw std::invalid_argument("renderer near " + std::to_string(near_m) + " / far " + std::to_string(far_m) +
                                " must satisfy 0 <= near < far");
  }
  if (!(ambient >= 0.0f && ambient <= 1.0f)) throw std::invalid_argument("renderer ambient " + std::to_string(ambient) + " must be in [0, 1]");
}

RayCaster::RayCaster(const Scene& scene) : scene_(&scene) {
  scene.validate();
  g_sink.last.clear();
  RTCDevice device = rtcNewDevice(nullptr);
  if (!device) {
    throw std::runtime_error("RayCaster: rtcNewDevice failed (Embree error " +
                             std::to_string(static_cast<int>(rtcGetDeviceError(nullptr))) + ")");
  }
  device_ = device;
  try {
    rtcSetDeviceErrorFunction(device, on_embree_error, &g_sink);
    RTCScene rs = rtcNewScene(device);
    check(device, "rtcNewScene");
    rtc_scene_ = rs;
    // Robust traversal: rays through shared edges of the closed boxes must not leak through.
    rtcSetSceneFlags(rs, RTC_SCENE_FLAG_ROBUST);
    rtcSetSceneBuildQuality(rs, RTC_BUILD_QUALITY_HIGH);
    if (!scene.triangles.empty()) {
      RTCGeometry geom = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_TRIANGLE);
      check(device, "rtcNewGeometry");
      auto* vb = static_cast<float*>(rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                                             3 * sizeof(float), scene.vertices.size()));
      auto* ib = static_cast<unsigned*>(rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                                                3 * sizeof(unsigned), scene.triangles.size()));
      if (!vb || !ib) {
        rtcReleaseGeometry(geom);
        check(device, "rtcSetNewGeometryBuffer");
        throw std::runtime_error("RayCaster: rtcSetNewGeometryBuffer returned null");
      }
      for (std::size_t i = 0; i < scene.vertices.size(); ++i) {
        vb[3 * i] = scene.vertices[i].x();
        vb[3 * i + 1] = scene.vertices[i].y();
        vb[3 * i + 2] = scene.vertices[i].z();
      }
      for (std::size_t i = 0; i < scene.triangles.size(); ++i) {
        for (int k = 0; k < 3; ++k) ib[3 * i + k] = static_cast<unsigned>(scene.triangles[i][k]);
      }
      rtcCommitGeometry(geom);
      rtcAttachGeometry(rs, geom);
      rtcReleaseGeometry(geom);  // the scene holds its own reference
      check(device, "geometry commit");
    }
    rtcCommitScene(rs);
    check(device, "rtcCommitScene (BVH build)");
    // Later errors (none expected from queries) must not write into this thread's sink.
    rtcSetDeviceErrorFunction(device, nullptr, nullptr);
  } catch (...) {
    if (rtc_scene_) rtcReleaseScene(as_scene(rtc_scene_));
    rtcReleaseDevice(device);
    throw;
  }
}

RayCaster::~RayCaster() {
  if (rtc_scene_) rtcReleaseScene(as_scene(rtc_scene_));
  if (device_) rtcReleaseDevice(static_cast<RTCDevice>(device_));
}

std::optional<RayHit> RayCaster::first_hit(const Eigen::Vector3f& origin, const Eigen::Vector3f& dir, float t_near,
                                           float t_far) const {
  const float n = dir.norm();
  if (!(n > 0.0f)) throw std::invalid_argument("first_hit: zero ray direction");
  const Eigen::Vector3f d = dir / n;
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  RTCRayHit rh;
  init_ray(rh.ray, origin, d, t_near, t_far);
  rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rh.hit.primID = RTC_INVALID_GEOMETRY_ID;
  rtcIntersect1(as_scene(rtc_scene_), &ctx, &rh);
  if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) return std::nullopt;
  RayHit hit;
  hit.distance = rh.ray.tfar;
  hit.point_world = origin + hit.distance * d;
  Eigen::Vector3f ng(rh.hit.Ng_x, rh.hit.Ng_y, rh.hit.Ng_z);
  ng.normalize();
  if (ng.dot(d) > 0) ng = -ng;
  hit.normal_world = ng;
  hit.triangle = static_cast<int>(rh.hit.primID);
  hit.instance = scene_->face_instance[rh.hit.primID];
  return hit;
}

bool RayCaster::visible(const Eigen::Vector3f& from, const Eigen::Vector3f& to, float eps) const {
  const Eigen::Vector3f d = to - from;
  const float len = d.norm();
  if (len <= 2.0f * eps) return true;
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  RTCRay ray;
  init_ray(ray, from, d / len, eps, len - eps);
  rtcOccluded1(as_scene(rtc_scene_), &ctx, &ray);
  // Embree sets tfar to -inf when something blocks the segment.
  return ray.tfar >= 0.0f;
}

std::vector<bool> RayCaster::visible(const Eigen::Vector3f& from, const std::vector<Eigen::Vector3f>& to,
                                     float eps) const {
  std::vector<bool> out(to.size());
  for (std::size_t i = 0; i < to.size(); ++i) out[i] = visible(from, to[i], eps);
  return out;
}

// ---- Renderer --------------------------------------------------------------------------------

Renderer::Renderer(const Scene& scene, RendererConfig config) : caster_(scene), config_(std::move(config)) {
  config_.validate();
}

Renderer::~Renderer() = default;

RgbdFrame Renderer::render_one(const Eigen::Isometry3f& T_world_cam, const CameraIntrinsics& k) const {
  return std::move(render({T_world_cam}, k).front());
}

std::vector<RgbdFrame> Renderer::render(const std::vector<Eigen::Isometry3f>& poses, const CameraIntrinsics& k) const {
  k.validate();
  std::vector<RgbdFrame> frames(poses.size());
  for (std::size_t f = 0; f < poses.size(); ++f) {
    if (!poses[f].matrix().allFinite()) throw std::invalid_argument("render: pose " + std::to_string(f) + " is not finite");
    frames[f].rgb.create(k.height, k.width, CV_8UC3);
    frames[f].depth.create(k.height, k.width, CV_32FC1);
    frames[f].instance.create(k.height, k.width, CV_32SC1);
    frames[f].T_world_cam = poses[f];
  }
  if (poses.empty()) return frames;

  // Unit ray directions in the camera frame and 1/|ray_cam| (depth = t * that), shared by all
  // views of this call: computed once, read-only in the workers.
  std::vector<Eigen::Vector3f> dir_cam(static_cast<std::size_t>(k.width) * k.height);
  std::vector<float> inv_len_cam(dir_cam.size());
  for (int row = 0; row < k.height; ++row) {
    for (int col = 0; col < k.width; ++col) {
      const Eigen::Vector3f d = k.ray_cam(static_cast<float>(col), static_cast<float>(row));
      const std::size_t i = static_cast<std::size_t>(row) * k.width + col;
      inv_len_cam[i] = 1.0f / d.norm();
      dir_cam[i] = d * inv_len_cam[i];
    }
  }
  constexpr int kTileRows = 8;  // a multiple of the 4-row packets
  const int tiles_per_frame = (k.height + kTileRows - 1) / kTileRows;
  const long total_tiles = static_cast<long>(tiles_per_frame) * static_cast<long>(poses.size());
  const Scene& scene = caster_.scene();
  RTCScene rs = as_scene(caster_.rtc_scene());
  const Eigen::Vector3f sky = Eigen::Vector3f(0.3f, 0.5f, 0.8f).normalized();
  const float amb = config_.ambient;
  const Eigen::Vector3f bg = config_.background;
  const std::uint8_t bg_rgb[3] = {static_cast<std::uint8_t>(std::clamp(bg.x(), 0.f, 255.f)),
                                  static_cast<std::uint8_t>(std::clamp(bg.y(), 0.f, 255.f)),
                                  static_cast<std::uint8_t>(std::clamp(bg.z(), 0.f, 255.f))};

  // Shades one hit (or miss) into the frame's pixel (row, col).
  auto write_pixel = [&](RgbdFrame& fr, int row, int col, const Eigen::Vector3f& d, float inv_len, float tfar,
                         unsigned geom, unsigned prim, float u, float v, Eigen::Vector3f n) {
    auto* rgb = fr.rgb.ptr<std::uint8_t>(row) + 3 * col;
    if (geom == RTC_INVALID_GEOMETRY_ID) {
      rgb[0] = bg_rgb[0];
      rgb[1] = bg_rgb[1];
      rgb[2] = bg_rgb[2];
      fr.depth.ptr<float>(row)[col] = 0.0f;
      fr.instance.ptr<std::int32_t>(row)[col] = -1;
      return;
    }
    // Distance along the unit ray times cos(angle to the axis) = z in the camera frame.
    fr.depth.ptr<float>(row)[col] = tfar * inv_len;
    fr.instance.ptr<std::int32_t>(row)[col] = scene.face_instance[prim];
    const float nn = n.norm();
    n = nn > 0 ? Eigen::Vector3f(n / nn) : Eigen::Vector3f(-d);
    const float shade = amb + (1.0f - amb) * (0.6f * std::abs(n.dot(d)) + 0.4f * std::abs(n.dot(sky)));
    const auto& tri = scene.triangles[prim];
    const float w = 1.0f - u - v;
    const Rgb8& c0 = scene.colours[static_cast<std::size_t>(tri[0])];
    const Rgb8& c1 = scene.colours[static_cast<std::size_t>(tri[1])];
    const Rgb8& c2 = scene.colours[static_cast<std::size_t>(tri[2])];
    for (int ch = 0; ch < 3; ++ch) {
      const float c = (w * c0[ch] + u * c1[ch] + v * c2[ch]) * shade;
      rgb[ch] = static_cast<std::uint8_t>(std::clamp(c + 0.5f, 0.0f, 255.0f));
    }
  };

  // Each tile owns distinct rows of one frame: no two threads write the same memory. Rays go to
  // Embree as coherent 4x4 packets (rtcIntersect16).
  auto render_tile = [&](std::size_t tile, int) {
    RTCIntersectContext ctx;
    rtcInitIntersectContext(&ctx);
    ctx.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
    alignas(64) RTCRayHit16 rh;
    alignas(64) int valid[16];
    Eigen::Vector3f dirs[16];
    float inv_lens[16];
    const long t = static_cast<long>(tile);
    const int f = static_cast<int>(t / tiles_per_frame);
    const int r0 = static_cast<int>(t % tiles_per_frame) * kTileRows;
    const int r1 = std::min(k.height, r0 + kTileRows);
    RgbdFrame& fr = frames[static_cast<std::size_t>(f)];
    const Eigen::Matrix3f R = poses[static_cast<std::size_t>(f)].linear();
    const Eigen::Vector3f o = poses[static_cast<std::size_t>(f)].translation();
    for (int rb = r0; rb < r1; rb += 4) {
      for (int cb = 0; cb < k.width; cb += 4) {
        for (int i = 0; i < 16; ++i) {
          const int row = rb + i / 4, col = cb + i % 4;
          valid[i] = (row < r1 && col < k.width) ? -1 : 0;
          const std::size_t pix = valid[i] ? static_cast<std::size_t>(row) * k.width + col : 0;
          inv_lens[i] = inv_len_cam[pix];
          dirs[i] = R * dir_cam[pix];
          rh.ray.org_x[i] = o.x();
          rh.ray.org_y[i] = o.y();
          rh.ray.org_z[i] = o.z();
          rh.ray.dir_x[i] = dirs[i].x();
          rh.ray.dir_y[i] = dirs[i].y();
          rh.ray.dir_z[i] = dirs[i].z();
          rh.ray.tnear[i] = config_.near_m;
          rh.ray.tfar[i] = config_.far_m;
          rh.ray.time[i] = 0.0f;
          rh.ray.mask[i] = 0xFFFFFFFFu;
          rh.ray.id[i] = static_cast<unsigned>(i);
          rh.ray.flags[i] = 0;
          rh.hit.geomID[i] = RTC_INVALID_GEOMETRY_ID;
          rh.hit.instID[0][i] = RTC_INVALID_GEOMETRY_ID;
        }
        rtcIntersect16(valid, rs, &ctx, &rh);
        for (int i = 0; i < 16; ++i) {
          if (!valid[i]) continue;
          write_pixel(fr, rb + i / 4, cb + i % 4, dirs[i], inv_lens[i], rh.ray.tfar[i], rh.hit.geomID[i],
                      rh.hit.primID[i], rh.hit.u[i], rh.hit.v[i],
                      Eigen::Vector3f(rh.hit.Ng_x[i], rh.hit.Ng_y[i], rh.hit.Ng_z[i]));
        }
      }
    }
  };

  foundation::parallel_for(foundation::resolve_threads(config_.threads), static_cast<std::size_t>(total_tiles),
                           render_tile);
  return frames;
}

}  // namespace insightmap::spatial
