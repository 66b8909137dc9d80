#include "recon/synthetic.h"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "core/parallel.h"

namespace mavis {
namespace {

Eigen::Vector3d RandomNormal3(cv::RNG& rng, double sigma) {
  return {rng.gaussian(sigma), rng.gaussian(sigma), rng.gaussian(sigma)};
}

// Two octaves of blurred noise so SIFT finds blobs at a few scales; wraps around in u.
cv::Mat BlobTexture(std::uint64_t seed) {
  cv::RNG rng(seed * 7919 + 17);
  cv::Mat fine(512, 1024, CV_32F), coarse(512, 1024, CV_32F);
  rng.fill(fine, cv::RNG::UNIFORM, 0.0, 1.0);
  rng.fill(coarse, cv::RNG::UNIFORM, 0.0, 1.0);
  cv::GaussianBlur(fine, fine, cv::Size(0, 0), 2.0);
  cv::GaussianBlur(coarse, coarse, cv::Size(0, 0), 6.0);
  cv::Mat tex = fine + 0.7 * coarse;
  cv::normalize(tex, tex, 0.0, 255.0, cv::NORM_MINMAX);
  return tex;
}

float Sample(const cv::Mat& tex, double u, double v) {
  const double x = u - std::floor(u / tex.cols) * tex.cols;
  const double y = v - std::floor(v / tex.rows) * tex.rows;
  const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
  const int x1 = (x0 + 1) % tex.cols, y1 = (y0 + 1) % tex.rows;
  const float fx = static_cast<float>(x - x0), fy = static_cast<float>(y - y0);
  const float a = tex.at<float>(y0, x0) * (1 - fx) + tex.at<float>(y0, x1) * fx;
  const float b = tex.at<float>(y1, x0) * (1 - fx) + tex.at<float>(y1, x1) * fx;
  return a * (1 - fy) + b * fy;
}

}  // namespace

Rigid3d SyntheticOrbitPose(const SyntheticSceneOptions& o, int index) {
  const int ring = index / o.cameras_per_ring;
  const int k = index % o.cameras_per_ring;
  // Rings are staggered so their cameras do not line up vertically.
  const double phi = 2.0 * M_PI * (k + 0.5 * (ring % 2)) / o.cameras_per_ring;
  const Eigen::Vector3d centre(o.orbit_radius * std::cos(phi), o.orbit_radius * std::sin(phi),
                               o.ring_bottom + ring * o.ring_spacing);
  const Eigen::Vector3d target(0.0, 0.0, 0.5 * o.column_height);
  const Eigen::Vector3d z = (target - centre).normalized();
  const Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitZ()).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d world_from_cam;
  world_from_cam << x, y, z;
  return Rigid3d(Eigen::Quaterniond(world_from_cam), centre).Inverse();
}

Rigid3d PerturbPose(const Rigid3d& cam_from_world, double position_noise, double rotation_noise_deg,
                    cv::RNG& rng) {
  Rigid3d world_from_cam = cam_from_world.Inverse();
  const Eigen::Vector3d omega = RandomNormal3(rng, rotation_noise_deg * M_PI / 180.0 / std::sqrt(3.0));
  const Eigen::Quaterniond dq(Eigen::AngleAxisd(omega.norm(), omega.norm() > 0 ? omega.normalized()
                                                                                : Eigen::Vector3d::UnitX()));
  world_from_cam.rotation = (world_from_cam.rotation * dq).normalized();
  world_from_cam.translation += RandomNormal3(rng, position_noise / std::sqrt(3.0));
  return world_from_cam.Inverse();
}

SyntheticScene MakeSyntheticScene(const SyntheticSceneOptions& o) {
  cv::RNG rng(o.seed);
  SyntheticScene scene;
  Reconstruction& rec = scene.reconstruction;
  rec.camera = o.camera;
  const int n_images = o.rings * o.cameras_per_ring;
  for (int i = 0; i < n_images; ++i) {
    const Rigid3d truth = SyntheticOrbitPose(o, i);
    scene.true_cam_from_world.push_back(truth);
    RefineImage image;
    image.frame_id = i;
    image.timestamp = 0.1 * i;
    image.name = "frames/" + std::to_string(i) + ".png";
    image.prior_cam_from_world = PerturbPose(truth, o.position_noise, o.rotation_noise_deg, rng);
    image.cam_from_world = image.prior_cam_from_world;
    rec.images.push_back(std::move(image));
  }
  // The column hides what lies behind it: the segment's closest approach to its axis (in xy).
  auto hidden = [&](const Eigen::Vector3d& from, const Eigen::Vector3d& to) {
    const Eigen::Vector2d a = from.head<2>(), d = (to - from).head<2>();
    const double t = std::clamp(-a.dot(d) / std::max(d.squaredNorm(), 1e-12), 0.0, 1.0);
    return (a + t * d).norm() < o.column_radius && t < 1.0 - 1e-6;
  };
  for (int p = 0; p < o.num_points + o.num_floor_points; ++p) {
    Eigen::Vector3d x, normal;
    if (p < o.num_points) {
      const double phi = rng.uniform(0.0, 2.0 * M_PI);
      const double z = rng.uniform(0.05, o.column_height - 0.05);
      normal = Eigen::Vector3d(std::cos(phi), std::sin(phi), 0.0);
      x = o.column_radius * normal + Eigen::Vector3d(0, 0, z);
    } else {
      const double phi = rng.uniform(0.0, 2.0 * M_PI);
      const double r = std::sqrt(rng.uniform(std::pow(o.column_radius + 0.1, 2), std::pow(o.orbit_radius - 0.3, 2)));
      normal = Eigen::Vector3d::UnitZ();
      x = Eigen::Vector3d(r * std::cos(phi), r * std::sin(phi), 0.0);
    }
    Point3D point;
    for (int i = 0; i < n_images; ++i) {
      const Rigid3d& cam_from_world = scene.true_cam_from_world[i];
      const Eigen::Vector3d centre = cam_from_world.Inverse().translation;
      if (normal.dot((centre - x).normalized()) <= std::cos(o.max_incidence_deg * M_PI / 180.0)) continue;
      if (p >= o.num_points && hidden(centre, x)) continue;
      const Eigen::Vector3d x_in_cam = cam_from_world * x;
      if (x_in_cam.z() < 0.1) continue;
      const Eigen::Vector2d px = o.camera.ImgFromCam(x_in_cam);
      if (px.x() < 0 || px.y() < 0 || px.x() > o.camera.width - 1 || px.y() > o.camera.height - 1) continue;
      RefineImage& image = rec.images[i];
      point.track.push_back({i, static_cast<int>(image.keypoints.size())});
      image.keypoints.push_back(px + Eigen::Vector2d(rng.gaussian(o.pixel_noise), rng.gaussian(o.pixel_noise)));
    }
    if (point.track.size() < 2) {
      // Drop the keypoints again so every keypoint belongs to a track.
      for (const TrackElement& e : point.track) rec.images[e.image].keypoints.pop_back();
      continue;
    }
    scene.true_points.push_back(x);
    rec.points.push_back(std::move(point));
  }
  return scene;
}

cv::Mat RenderSyntheticColumn(const SyntheticSceneOptions& o, const Rigid3d& cam_from_world) {
  static const cv::Mat texture = BlobTexture(0);
  const Rigid3d world_from_cam = cam_from_world.Inverse();
  const Eigen::Vector3d c = world_from_cam.translation;
  const double texels_per_metre = 256.0;
  cv::Mat image(o.camera.height, o.camera.width, CV_8U);
  ParallelFor(image.rows, [&](std::size_t begin, std::size_t end) {
    for (std::size_t r = begin; r < end; ++r) {
      for (int col = 0; col < image.cols; ++col) {
        const Eigen::Vector3d d = world_from_cam.rotation * o.camera.CamFromImg({double(col), double(r)});
        double value = 40.0;
        // Cylinder x² + y² = R² hit from outside: smallest positive root.
        const double a = d.x() * d.x() + d.y() * d.y();
        const double b = 2.0 * (c.x() * d.x() + c.y() * d.y());
        const double cc = c.x() * c.x() + c.y() * c.y() - o.column_radius * o.column_radius;
        const double disc = b * b - 4 * a * cc;
        double t_hit = -1.0;
        if (a > 1e-12 && disc >= 0) {
          const double t = (-b - std::sqrt(disc)) / (2 * a);
          const double z = c.z() + t * d.z();
          if (t > 0 && z >= 0 && z <= o.column_height) {
            t_hit = t;
            const Eigen::Vector3d p = c + t * d;
            const double u = std::atan2(p.y(), p.x()) / (2 * M_PI) * texture.cols * o.texture_repeats;
            value = Sample(texture, u, z * texels_per_metre);
          }
        }
        if (o.floor && t_hit < 0 && d.z() < -1e-9) {
          const Eigen::Vector3d p = c + (-c.z() / d.z()) * d;  // the floor z = 0
          value = 0.6 * Sample(texture, p.x() * texels_per_metre + 300.0, p.y() * texels_per_metre + 100.0);
        }
        image.at<std::uint8_t>(static_cast<int>(r), col) = cv::saturate_cast<std::uint8_t>(value);
      }
    }
  }, 8);
  return image;
}

}  // namespace mavis
