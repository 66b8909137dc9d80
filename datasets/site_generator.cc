// Hand-written procedural building generator: boxes, prisms and cylinders with outward,
// counter-clockwise faces, labelled and textured, laid out per preset with seeded jitter.
#include "datasets/site_generator.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <map>
#include <optional>
#include <random>
#include <stdexcept>

#include <Eigen/Geometry>
#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "datasets/materials.h"

namespace mavis {
namespace {

using Eigen::Vector2d;
using Eigen::Vector3d;

// Portable uniform draws (std distributions differ between standard libraries).
class Rng {
 public:
  explicit Rng(std::uint64_t seed) : engine_(seed) {}
  double Uniform(double a, double b) { return a + (b - a) * static_cast<double>(engine_() >> 11) * 0x1.0p-53; }
  int Int(int a, int b) { return a + static_cast<int>((engine_() >> 11) % static_cast<std::uint64_t>(b - a + 1)); }
  bool Chance(double p) { return Uniform(0, 1) < p; }

 private:
  std::mt19937_64 engine_;
};

struct Style {
  std::uint8_t label = 0;
  int instance = -1;
  int material = 0;
};

// An axis-aligned footprint used to keep clutter out of structures and passages.
struct Footprint {
  Vector2d min, max;
  bool Overlaps(const Footprint& o, double margin) const {
    return min.x() - margin < o.max.x() && o.min.x() < max.x() + margin && min.y() - margin < o.max.y() &&
           o.min.y() < max.y() + margin;
  }
};

// Unit direction of `yaw`, exact on the axes so axis-aligned faces land exactly on the bounds.
Vector2d Heading(double yaw) {
  Vector2d a(std::cos(yaw), std::sin(yaw));
  for (int i = 0; i < 2; ++i) {
    if (std::abs(a[i]) < 1e-12) a[i] = 0;
    if (std::abs(std::abs(a[i]) - 1) < 1e-12) a[i] = a[i] > 0 ? 1 : -1;
  }
  return a;
}

class Builder {
 public:
  Builder(Site& site, const SiteOptions& options) : site_(site), options_(options) {}

  // The material's index; its texture is painted in Finish().
  int Material(MaterialKind kind, const std::string& name, const std::string& text = "") {
    if (const auto it = material_index_.find(name); it != material_index_.end()) return it->second;
    const std::uint64_t seed = static_cast<std::uint64_t>(options_.seed) * 1000003ull + material_index_.size();
    site_.materials.push_back({name, cv::Mat(), MetresPerTexture(kind)});
    pending_.push_back({kind, text, seed});
    material_index_[name] = static_cast<int>(site_.materials.size() - 1);
    return material_index_[name];
  }
  double Mpt(const Style& s) const { return site_.materials[s.material].metres_per_texture; }

  // A planar quad p0..p3 counter-clockwise seen from outside, split into cells of at most
  // max_face_size. Texture coordinates are planar: vertical faces run u along the face (plus
  // `u_shift` metres) and v down the world z; horizontal faces use world x and y.
  void Quad(const Vector3d& p0, const Vector3d& p1, const Vector3d& p2, const Vector3d& p3, const Style& s,
            double u_shift = 0.0) {
    const Vector3d n = (p1 - p0).cross(p3 - p0).normalized();
    const int nu = std::max(1, static_cast<int>(std::ceil((p1 - p0).norm() / options_.max_face_size - 1e-9)));
    const int nv = std::max(1, static_cast<int>(std::ceil((p3 - p0).norm() / options_.max_face_size - 1e-9)));
    auto at = [&](double a, double b) { return (1 - b) * ((1 - a) * p0 + a * p1) + b * ((1 - a) * p3 + a * p2); };
    for (int j = 0; j < nv; ++j) {
      for (int i = 0; i < nu; ++i) {
        const double a0 = static_cast<double>(i) / nu, a1 = static_cast<double>(i + 1) / nu;
        const double b0 = static_cast<double>(j) / nv, b1 = static_cast<double>(j + 1) / nv;
        const Vector3d q[4] = {at(a0, b0), at(a1, b0), at(a1, b1), at(a0, b1)};
        const int base = Vertex(q[0], PlanarUv(q[0], n, s, u_shift));
        for (int k = 1; k < 4; ++k) Vertex(q[k], PlanarUv(q[k], n, s, u_shift));
        Face(base, base + 1, base + 2, s);
        Face(base, base + 2, base + 3, s);
      }
    }
  }

  void Triangle(const Vector3d& p0, const Vector3d& p1, const Vector3d& p2, const Style& s) {
    const Vector3d n = (p1 - p0).cross(p2 - p0).normalized();
    const int base = Vertex(p0, PlanarUv(p0, n, s, 0));
    Vertex(p1, PlanarUv(p1, n, s, 0));
    Vertex(p2, PlanarUv(p2, n, s, 0));
    Face(base, base + 1, base + 2, s);
  }

  // A box standing on z0 with footprint `size` (x along yaw, y across) centred at `c`.
  // `centre_u` centres the texture's u = kColumnLabelU on every side face (numbered columns).
  void Box(const Vector2d& c, double z0, double z1, const Vector2d& size, double yaw, const Style& s,
           bool centre_u = false) {
    const Vector2d a = Heading(yaw), b(-a.y(), a.x());
    const Vector2d ha = a * size.x() / 2, hb = b * size.y() / 2;
    auto p = [&](const Vector2d& xy, double z) { return Vector3d(xy.x(), xy.y(), z); };
    const Vector2d corner[4] = {c - ha - hb, c + ha - hb, c + ha + hb, c - ha + hb};  // counter-clockwise
    for (int k = 0; k < 4; ++k) {
      const Vector2d& l = corner[k];
      const Vector2d& r = corner[(k + 1) % 4];
      double shift = 0;
      if (centre_u) {
        const Vector2d mid = (l + r) / 2, right = (r - l).normalized();
        shift = kColumnLabelU * Mpt(s) - mid.dot(right);
      }
      Quad(p(l, z0), p(r, z0), p(r, z1), p(l, z1), s, shift);
    }
    Quad(p(corner[0], z1), p(corner[1], z1), p(corner[2], z1), p(corner[3], z1), s);
    Quad(p(corner[0], z0), p(corner[3], z0), p(corner[2], z0), p(corner[1], z0), s);
  }

  // A closed cylinder (prism with `segments` sides) from a to b; u runs around the
  // circumference from `u0` (in repeats), v down the axis.
  void Cylinder(const Vector3d& a, const Vector3d& b, double radius, int segments, const Style& s, double u0 = 0) {
    const Vector3d d = (b - a).normalized();
    const Vector3d helper = std::abs(d.z()) < 0.9 ? Vector3d::UnitZ() : Vector3d::UnitX();
    Vector3d e1 = helper.cross(d).normalized();
    if (std::abs(d.z()) > 0.9) e1 = Vector3d::UnitX();
    const Vector3d e2 = d.cross(e1);  // (e1, e2, d) right-handed, so the sides face outwards
    const double mpt = Mpt(s), length = (b - a).norm();
    const double ta = a.dot(d);
    auto ring = [&](int k) {
      const double t = 2 * M_PI * k / segments;
      return Vector3d(radius * (std::cos(t) * e1 + std::sin(t) * e2));
    };
    const int side = static_cast<int>(site_.mesh.vertices.size());
    for (int k = 0; k <= segments; ++k) {
      const double u = u0 + radius * 2 * M_PI * k / segments / mpt;
      const Vector3d r = ring(k % segments);
      Vertex(a + r, {u, -ta / mpt});
      Vertex(b + r, {u, -(ta + length) / mpt});
    }
    for (int k = 0; k < segments; ++k) {
      const int i = side + 2 * k;
      Face(i, i + 2, i + 3, s);
      Face(i, i + 3, i + 1, s);
    }
    for (int cap = 0; cap < 2; ++cap) {
      const Vector3d& c = cap ? b : a;
      const int centre = Vertex(c, {0.5, 0.5});
      for (int k = 0; k < segments; ++k) Vertex(c + ring(k), {0.5 + radius * std::cos(2 * M_PI * k / segments) / mpt,
                                                         0.5 + radius * std::sin(2 * M_PI * k / segments) / mpt});
      for (int k = 0; k < segments; ++k) {
        const int i = centre + 1 + k, j = centre + 1 + (k + 1) % segments;
        if (cap) Face(centre, i, j, s);
        else Face(centre, j, i, s);
      }
    }
  }

  // A ramp on the floor over [x0, x1] x [y0, y1] rising to `height` at x1 (at x0 if `high_at_x0`).
  void Ramp(double x0, double x1, double y0, double y1, double height, const Style& s, bool high_at_x0 = false) {
    // The mirrored ramp is the same solid reflected in x, so every face's winding flips too.
    auto at = [&](double x, double y, double z) { return Vector3d(high_at_x0 ? x0 + x1 - x : x, y, z); };
    const Vector3d A = at(x0, y0, 0), B = at(x1, y0, 0), C = at(x1, y1, 0), D = at(x0, y1, 0), E = at(x1, y0, height),
                   F = at(x1, y1, height);
    auto quad = [&](const Vector3d& p0, const Vector3d& p1, const Vector3d& p2, const Vector3d& p3) {
      if (high_at_x0) Quad(p0, p3, p2, p1, s);
      else Quad(p0, p1, p2, p3, s);
    };
    auto triangle = [&](const Vector3d& p0, const Vector3d& p1, const Vector3d& p2) {
      if (high_at_x0) Triangle(p0, p2, p1, s);
      else Triangle(p0, p1, p2, s);
    };
    quad(A, D, C, B);
    quad(A, E, F, D);
    quad(B, C, F, E);
    triangle(A, B, E);
    triangle(D, F, C);
  }

  // An instance's record; bbox is filled in by Finish() from its faces.
  void Instance(SiteInstance instance) { site_.instances.push_back(std::move(instance)); }

  void Finish() {
    // Serial on purpose: measured on 2 shared cores, painting materials in parallel was slower
    // (the work is allocation- and memory-bound, and OpenCV threads inside already).
    for (std::size_t i = 0; i < pending_.size(); ++i) {
      mavis::Material& m = site_.materials[i];
      m = MakeMaterial(pending_[i].kind, m.name, options_.texture_size, pending_[i].seed, pending_[i].text);
    }
    std::map<int, std::pair<Vector3d, Vector3d>> box;
    const SiteMesh& m = site_.mesh;
    for (std::size_t f = 0; f < m.faces.size(); ++f) {
      const int id = m.face_instance[f];
      if (id < 0) continue;
      const auto it = box.try_emplace(id, Vector3d::Constant(1e30), Vector3d::Constant(-1e30)).first;
      for (int k = 0; k < 3; ++k) {
        const Vector3d v = m.vertices[m.faces[f][k]].cast<double>();
        it->second.first = it->second.first.cwiseMin(v);
        it->second.second = it->second.second.cwiseMax(v);
      }
    }
    for (SiteInstance& inst : site_.instances) {
      const auto it = box.find(inst.id);
      if (it == box.end()) throw std::logic_error(fmt::format("site generator: instance {} has no faces", inst.id));
      inst.bbox_min = it->second.first;
      inst.bbox_max = it->second.second;
    }
  }

 private:
  Eigen::Vector2f PlanarUv(const Vector3d& p, const Vector3d& n, const Style& s, double u_shift) const {
    const double mpt = Mpt(s);
    if (std::abs(n.z()) > 0.7) {
      return Eigen::Vector2f(p.x() / mpt, (n.z() > 0 ? -p.y() : p.y()) / mpt);
    }
    const Vector3d right = Vector3d::UnitZ().cross(n).normalized();
    const Vector3d up = n.cross(right);  // the face's own up (z for vertical faces)
    return Eigen::Vector2f((p.dot(right) + u_shift) / mpt, -p.dot(up) / mpt);
  }
  int Vertex(const Vector3d& p, const Eigen::Vector2f& uv) {
    site_.mesh.vertices.push_back(p.cast<float>());
    site_.mesh.uv.push_back(uv);
    return static_cast<int>(site_.mesh.vertices.size() - 1);
  }
  int Vertex(const Vector3d& p, std::initializer_list<double> uv) {
    return Vertex(p, Eigen::Vector2f(static_cast<float>(*uv.begin()), static_cast<float>(*(uv.begin() + 1))));
  }
  void Face(int a, int b, int c, const Style& s) {
    site_.mesh.faces.emplace_back(a, b, c);
    site_.mesh.face_label.push_back(s.label);
    site_.mesh.face_instance.push_back(s.instance);
    site_.mesh.face_material.push_back(static_cast<std::uint16_t>(s.material));
  }

  struct PendingMaterial {
    MaterialKind kind;
    std::string text;
    std::uint64_t seed;
  };

  Site& site_;
  const SiteOptions& options_;
  std::map<std::string, int> material_index_;
  std::vector<PendingMaterial> pending_;  // by material index
};

constexpr double kSlab = 0.3;   // floor and roof slab thickness below/above the inner box
constexpr double kOuter = 0.3;  // outer wall thickness outside the inner box

// An opening through a wall: a door (sill 0) or a window.
struct Door {
  double at;        // centre along the wall from its start, metres
  double width;
  double height;    // of the opening
  double sill = 0;  // bottom of the opening above the wall's foot
};

// A full-height recess in a wall's free face (a niche): the wall is `depth` thinner there.
struct Recess {
  double at = 0, width = 0, depth = 0;
};

enum class ColumnShape { kRectangular, kRound, kH };

// Lays out one preset; structures first (they claim footprints), clutter after.
class Layout {
 public:
  Layout(Site& site, const SiteOptions& options)
      : site_(site), options_(options), b_(site, options), rng_(static_cast<std::uint64_t>(options.seed) * 7919 + 17) {}

  Builder& builder() { return b_; }
  Rng& rng() { return rng_; }

  int WallMaterial(MaterialKind kind, const std::string& name) {
    if (options_.texture_poor_walls) return b_.Material(MaterialKind::kWhiteWall, "white_wall");
    return b_.Material(kind, name);
  }

  // Floor and roof slabs under and over the inner box, one instance each.
  void Shell() {
    const Vector3d lo = site_.bounds_min, hi = site_.bounds_max;
    const Vector2d c((lo.x() + hi.x()) / 2, (lo.y() + hi.y()) / 2);
    const Vector2d outer(hi.x() - lo.x() + 2 * kOuter, hi.y() - lo.y() + 2 * kOuter);
    ground_ = {static_cast<std::uint8_t>(Label::kGround), kGroundInstance, b_.Material(MaterialKind::kFloor, "floor")};
    roof_ = {static_cast<std::uint8_t>(Label::kRoof), kRoofInstance, b_.Material(MaterialKind::kRoof, "roof")};
    b_.Box(c, lo.z() - kSlab, lo.z(), outer, 0, ground_);
    b_.Box(c, hi.z(), hi.z() + kSlab, outer, 0, roof_);
    for (const auto& [id, label, z, nz] : {std::tuple{kGroundInstance, Label::kGround, lo.z(), 1.0},
                                          std::tuple{kRoofInstance, Label::kRoof, hi.z(), -1.0}}) {
      SiteInstance inst;
      inst.id = id;
      inst.label = label;
      inst.centre = Vector3d(c.x(), c.y(), z);
      inst.normal = Vector3d(0, 0, nz);
      inst.size = Vector3d(hi.x() - lo.x(), hi.y() - lo.y(), kSlab);
      b_.Instance(inst);
    }
  }

  // A wall along the segment start -> end (its centre line), `normal_side` +1 or -1 picks the
  // free side (left of the direction for +1). Doors and windows cut openings with a lintel
  // above (and a parapet below a window); a recess thins the wall from the free side.
  int Wall(const Vector2d& start, const Vector2d& end, double thickness, double z0, double z1, int material,
           int normal_side, const std::vector<Door>& doors = {}, const Recess& recess = {}) {
    const int id = kFirstWallInstance + walls_++;
    const Style s{static_cast<std::uint8_t>(Label::kWall), id, material};
    const Vector2d dir = (end - start).normalized();
    const Vector2d normal = Vector2d(-dir.y(), dir.x()) * normal_side;
    const double length = (end - start).norm(), yaw = std::atan2(dir.y(), dir.x());
    std::vector<Door> sorted = doors;
    std::sort(sorted.begin(), sorted.end(), [](const Door& a, const Door& b) { return a.at < b.at; });
    auto box = [&](double a, double b, double za, double zb) {
      if (b - a < 1e-3 || zb - za < 1e-3) return;
      b_.Box(start + dir * (a + b) / 2, za, zb, Vector2d(b - a, thickness), yaw, s);
    };
    // Full-height stretches: split at the recess, whose box is set back from the free face.
    auto piece = [&](double a, double b) {
      const double ra = recess.at - recess.width / 2, rb = recess.at + recess.width / 2;
      if (recess.width <= 0 || rb <= a || ra >= b) return box(a, b, z0, z1);
      box(a, std::max(a, ra), z0, z1);
      const double lo = std::max(a, ra), hi = std::min(b, rb);
      b_.Box(start + dir * (lo + hi) / 2 - normal * recess.depth / 2, z0, z1,
             Vector2d(hi - lo, thickness - recess.depth), yaw, s);
      box(std::min(b, rb), b, z0, z1);
    };
    double from = 0;
    for (const Door& d : sorted) {
      piece(from, d.at - d.width / 2);
      box(d.at - d.width / 2, d.at + d.width / 2, z0, z0 + d.sill);
      box(d.at - d.width / 2, d.at + d.width / 2, z0 + d.sill + d.height, z1);
      from = d.at + d.width / 2;
    }
    piece(from, length);
    SiteInstance inst;
    inst.id = id;
    inst.label = Label::kWall;
    const Vector2d mid = (start + end) / 2;
    inst.centre = Vector3d(mid.x(), mid.y(), (z0 + z1) / 2);
    inst.normal = Vector3d(normal.x(), normal.y(), 0);
    inst.yaw = yaw;
    inst.size = Vector3d(length, thickness, z1 - z0);
    b_.Instance(inst);
    Claim(start, end, thickness);
    wall_lines_.push_back({start, end, thickness});
    return id;
  }

  // An outer wall whose inner face runs from a to b (counter-clockwise around the hall, so
  // the hall is on the left).
  int OuterWall(const Vector2d& a, const Vector2d& b, int material, const std::vector<Door>& doors = {}) {
    const Vector2d dir = (b - a).normalized();
    const Vector2d out(dir.y(), -dir.x());
    return Wall(a + out * kOuter / 2, b + out * kOuter / 2, kOuter, site_.bounds_min.z(), site_.bounds_max.z(),
                material, +1, doors);
  }

  // A column from floor to roof; numbered columns get their own material with "C-n" painted.
  // An H-section (a steel column) has flanges across y and a web along it.
  int Column(const Vector2d& c, const Vector2d& size, bool round) {
    return Column(c, size, round ? ColumnShape::kRound : ColumnShape::kRectangular);
  }
  int Column(const Vector2d& c, const Vector2d& size, ColumnShape shape) {
    const int number = ++columns_;
    const int id = kFirstColumnInstance + number - 1;
    const int material = b_.Material(MaterialKind::kColumn, fmt::format("column_{:02d}", number),
                                     fmt::format("C-{:02d}", number));
    const Style s{static_cast<std::uint8_t>(Label::kColumn), id, material};
    const double z0 = site_.bounds_min.z(), z1 = site_.bounds_max.z();
    const bool round = shape == ColumnShape::kRound;
    if (round) {
      // u0 puts the painted number facing -y (towards the camera of a typical approach).
      const double r = size.x() / 2;
      b_.Cylinder(Vector3d(c.x(), c.y(), z0), Vector3d(c.x(), c.y(), z1), r, 28, s,
                  kColumnLabelU - r * 1.5 * M_PI / b_.Mpt(s));
    } else if (shape == ColumnShape::kH) {
      const double flange = std::max(0.02, 0.08 * size.y()), web = std::max(0.015, 0.05 * size.x());
      for (const double side : {-1.0, 1.0}) {
        b_.Box(c + Vector2d(0, side * (size.y() - flange) / 2), z0, z1, {size.x(), flange}, 0, s, true);
      }
      b_.Box(c, z0, z1, {web, size.y() - 2 * flange}, 0, s, true);
    } else {
      b_.Box(c, z0, z1, size, 0, s, true);
    }
    SiteInstance inst;
    inst.id = id;
    inst.label = Label::kColumn;
    inst.round = round;
    inst.centre = Vector3d(c.x(), c.y(), z0);
    inst.normal = Vector3d::UnitZ();
    inst.size = Vector3d(size.x(), round ? size.x() : size.y(), z1 - z0);
    b_.Instance(inst);
    const Vector2d h = Vector2d(inst.size.x(), inst.size.y()) / 2;
    columns_taken_.push_back({c - h, c + h});
    return id;
  }

  // Distance from `p` to the nearest face of a wall built so far (infinity when none).
  double WallDistance(const Vector2d& p) const {
    double best = std::numeric_limits<double>::infinity();
    for (const WallLine& w : wall_lines_) {
      const Vector2d d = w.end - w.start;
      const double t = std::clamp((p - w.start).dot(d) / d.squaredNorm(), 0.0, 1.0);
      best = std::min(best, (p - (w.start + t * d)).norm() - w.thickness / 2);
    }
    return best;
  }
  const std::vector<Footprint>& columns_taken() const { return columns_taken_; }
  // Whether `p` is within `margin` of a claimed footprint.
  bool Taken(const Vector2d& p, double margin) const {
    const Footprint f{p, p};
    return std::any_of(taken_.begin(), taken_.end(), [&](const Footprint& t) { return f.Overlaps(t, margin); });
  }

  // A record in site.json "features" (bbox filled from the instance when `instance` >= 0 and
  // no box is given).
  void Feature(const std::string& kind, int instance, const Vector3d& lo = Vector3d::Zero(),
               const Vector3d& hi = Vector3d::Zero()) {
    nlohmann::json f = {{"kind", kind}, {"instance", instance}};
    if (lo != hi) f["bbox_min"] = {lo.x(), lo.y(), lo.z()}, f["bbox_max"] = {hi.x(), hi.y(), hi.z()};
    site_.features.push_back(f);
  }

  void Claim(const Vector2d& a, const Vector2d& b, double thickness) {
    taken_.push_back({a.cwiseMin(b) - Vector2d::Constant(thickness / 2), a.cwiseMax(b) + Vector2d::Constant(thickness / 2)});
  }
  void Claim(const Footprint& f) { taken_.push_back(f); }

  // A random free spot for a footprint w x d inside [lo, hi], `margin` from anything claimed
  // and kColumnClearance from columns, so an orbit around any column is free of clutter.
  std::optional<Vector2d> Place(double w, double d, const Vector2d& lo, const Vector2d& hi, double margin) {
    constexpr double kColumnClearance = 2.5;
    for (int attempt = 0; attempt < 400; ++attempt) {
      const Vector2d c(rng_.Uniform(lo.x() + w / 2, hi.x() - w / 2), rng_.Uniform(lo.y() + d / 2, hi.y() - d / 2));
      const Footprint f{c - Vector2d(w / 2, d / 2), c + Vector2d(w / 2, d / 2)};
      bool free = true;
      for (const Footprint& t : taken_) free = free && !f.Overlaps(t, margin);
      for (const Footprint& t : columns_taken_) free = free && !f.Overlaps(t, std::max(margin, kColumnClearance));
      if (free) {
        taken_.push_back(f);
        return c;
      }
    }
    return std::nullopt;
  }

  Style Clutter(MaterialKind kind, const std::string& name) {
    return {static_cast<std::uint8_t>(Label::kOther), -1, b_.Material(kind, name)};
  }

  // Pallet with stacked cartons.
  void BoxStack(const Vector2d& c, double yaw) {
    const Style card = Clutter(MaterialKind::kCardboard, "cardboard");
    b_.Box(c, 0, 0.15, {1.2, 1.0}, yaw, card);
    double z = 0.15;
    const int layers = rng_.Int(1, 3);
    for (int k = 0; k < layers; ++k) {
      const double h = rng_.Uniform(0.35, 0.6);
      const Vector2d jitter(rng_.Uniform(-0.05, 0.05), rng_.Uniform(-0.05, 0.05));
      b_.Box(c + jitter, z, z + h, {rng_.Uniform(1.0, 1.15), rng_.Uniform(0.8, 0.95)}, yaw + rng_.Uniform(-0.05, 0.05),
             card);
      z += h;
    }
  }

  // A mobile scaffold tower: four standards, ledgers on every lift, two decks, a brace.
  void Scaffold(const Vector2d& c, double yaw, double height) {
    const Style metal = Clutter(MaterialKind::kMetal, "metal");
    const Vector2d a(std::cos(yaw), std::sin(yaw)), b(-std::sin(yaw), std::cos(yaw));
    const double L = 2.5, W = 1.3;
    Vector3d leg[4];
    const Vector2d offs[4] = {-a * L / 2 - b * W / 2, a * L / 2 - b * W / 2, a * L / 2 + b * W / 2, -a * L / 2 + b * W / 2};
    for (int k = 0; k < 4; ++k) {
      leg[k] = Vector3d(c.x() + offs[k].x(), c.y() + offs[k].y(), 0);
      b_.Cylinder(leg[k], leg[k] + Vector3d(0, 0, height), 0.024, 8, metal);
    }
    for (double z = 1.0; z <= height + 1e-6; z += (height - 1.0) / 3) {
      for (int k = 0; k < 4; ++k) {
        b_.Cylinder(leg[k] + Vector3d(0, 0, z), leg[(k + 1) % 4] + Vector3d(0, 0, z), 0.024, 8, metal);
      }
    }
    b_.Cylinder(leg[0] + Vector3d(0, 0, 0.2), leg[1] + Vector3d(0, 0, height - 0.2), 0.024, 8, metal);
    for (const double z : {height / 2, height - 0.05}) b_.Box(c, z - 0.05, z, {L - 0.1, W - 0.1}, yaw, metal);
  }

  // A parked scissor lift: chassis, wheels, scissor arms, platform with rails.
  void ScissorLift(const Vector2d& c, double yaw) {
    const Style body = Clutter(MaterialKind::kMachine, "machine");
    const Style metal = Clutter(MaterialKind::kMetal, "metal");
    const Vector2d a(std::cos(yaw), std::sin(yaw)), b(-std::sin(yaw), std::cos(yaw));
    auto at = [&](double u, double v, double z) {
      const Vector2d p = c + a * u + b * v;
      return Vector3d(p.x(), p.y(), z);
    };
    b_.Box(c, 0.15, 0.9, {2.3, 1.1}, yaw, body);
    for (const double u : {-0.85, 0.85}) {
      b_.Cylinder(at(u, -0.6, 0.2), at(u, -0.5, 0.2), 0.2, 12, metal);
      b_.Cylinder(at(u, 0.5, 0.2), at(u, 0.6, 0.2), 0.2, 12, metal);
    }
    const double top = 2.6;
    for (const double v : {-0.45, 0.45}) {
      for (int k = 0; k < 2; ++k) {
        const double z0 = 0.9 + k * (top - 0.9) / 2, z1 = z0 + (top - 0.9) / 2;
        b_.Cylinder(at(-0.9, v, z0), at(0.9, v, z1), 0.04, 8, body);
        b_.Cylinder(at(0.9, v, z0), at(-0.9, v, z1), 0.04, 8, body);
      }
    }
    b_.Box(c, top, top + 0.12, {2.5, 1.15}, yaw, body);
    for (const auto& [u, v] : {std::pair{-1.2, -0.55}, std::pair{1.2, -0.55}, std::pair{1.2, 0.55}, std::pair{-1.2, 0.55}}) {
      b_.Cylinder(at(u, v, top + 0.12), at(u, v, top + 1.2), 0.025, 8, body);
    }
    b_.Cylinder(at(-1.2, -0.55, top + 1.2), at(1.2, -0.55, top + 1.2), 0.025, 8, body);
    b_.Cylinder(at(-1.2, 0.55, top + 1.2), at(1.2, 0.55, top + 1.2), 0.025, 8, body);
  }

  // A forklift: body, counterweight, overhead guard and mast with forks.
  void Forklift(const Vector2d& c, double yaw) {
    const Style body = Clutter(MaterialKind::kMachine, "machine");
    const Style metal = Clutter(MaterialKind::kMetal, "metal");
    const Vector2d a(std::cos(yaw), std::sin(yaw)), b(-std::sin(yaw), std::cos(yaw));
    auto xy = [&](double u, double v) { return Vector2d(c + a * u + b * v); };
    auto at = [&](double u, double v, double z) {
      const Vector2d p = xy(u, v);
      return Vector3d(p.x(), p.y(), z);
    };
    b_.Box(c, 0.25, 1.2, {2.0, 1.1}, yaw, body);
    b_.Box(xy(-0.85, 0), 1.2, 1.6, {0.4, 1.1}, yaw, body);
    for (const auto& [u, v] : {std::pair{-0.7, -0.5}, std::pair{0.4, -0.5}, std::pair{0.4, 0.5}, std::pair{-0.7, 0.5}}) {
      b_.Cylinder(at(u, v, 1.2), at(u, v, 2.2), 0.03, 8, metal);
    }
    b_.Box(xy(-0.15, 0), 2.2, 2.25, {1.2, 1.05}, yaw, metal);
    for (const double v : {-0.35, 0.35}) {
      b_.Box(xy(1.1, v), 0.05, 2.6, {0.1, 0.1}, yaw, metal);
      b_.Box(xy(1.7, v * 0.8), 0.05, 0.12, {1.1, 0.12}, yaw, metal);
    }
    for (const double u : {-0.6, 0.6}) {
      b_.Cylinder(at(u, -0.6, 0.25), at(u, -0.45, 0.25), 0.25, 12, metal);
      b_.Cylinder(at(u, 0.45, 0.25), at(u, 0.6, 0.25), 0.25, 12, metal);
    }
  }

  // Pipes along a line at several heights, with brackets back to the wall every `spacing`.
  void PipeRun(const Vector2d& from, const Vector2d& to, const Vector2d& wall_dir, double offset,
               const std::vector<std::pair<double, double>>& z_radius, double spacing) {
    const Style metal = Clutter(MaterialKind::kMetal, "metal");
    const Vector2d d = (to - from).normalized();
    const double length = (to - from).norm();
    for (const auto& [z, r] : z_radius) {
      const Vector2d a = from + wall_dir * offset, b = to + wall_dir * offset;
      b_.Cylinder({a.x(), a.y(), z}, {b.x(), b.y(), z}, r, 12, metal);
      for (double s = spacing / 2; s < length; s += spacing) {
        const Vector2d p = from + d * s + wall_dir * (offset / 2);
        b_.Box(p, z - r - 0.06, z - r, {offset, 0.06}, std::atan2(wall_dir.y(), wall_dir.x()), metal);
      }
    }
    Claim(from, to + wall_dir * (offset + 0.2), 0.1);
  }

  // A free-hanging pipe (overhead, so it claims no floor).
  void Pipe(const Vector3d& a, const Vector3d& b, double radius) {
    b_.Cylinder(a, b, radius, 12, Clutter(MaterialKind::kMetal, "metal"));
  }

  // A cable tray (flat box) with hanger rods to the roof every `spacing`.
  void CableTray(const Vector2d& from, const Vector2d& to, double z, double width, double spacing) {
    const Style metal = Clutter(MaterialKind::kMetal, "metal");
    const Vector2d d = (to - from).normalized(), n(-d.y(), d.x());
    const double length = (to - from).norm(), yaw = std::atan2(d.y(), d.x());
    b_.Box((from + to) / 2, z, z + 0.1, {length, width}, yaw, metal);
    for (double s = spacing / 2; s < length; s += spacing) {
      for (const double side : {-1.0, 1.0}) {
        const Vector2d p = from + d * s + n * side * (width / 2 - 0.03);
        b_.Cylinder({p.x(), p.y(), z + 0.1}, {p.x(), p.y(), site_.bounds_max.z()}, 0.012, 6, metal);
      }
    }
  }

  const Style& ground() const { return ground_; }
  const Style& roof() const { return roof_; }

 private:
  Site& site_;
  const SiteOptions& options_;
  Builder b_;
  Rng rng_;
  Style ground_, roof_;
  struct WallLine {
    Vector2d start, end;
    double thickness;
  };
  int walls_ = 0, columns_ = 0;
  std::vector<Footprint> taken_, columns_taken_;
  std::vector<WallLine> wall_lines_;
};

void SetBounds(Site& site, const Vector3d& lo, const Vector3d& hi) {
  site.bounds_min = lo;
  site.bounds_max = hi;
}

// One bay of a garage: 4 columns (2 rectangular, 2 round), 2 interior walls, some clutter.
void Small(Layout& L, Site& site) {
  SetBounds(site, {0, 0, 0}, {16, 12, 4});
  Rng& rng = L.rng();
  L.Shell();
  const int concrete = L.WallMaterial(MaterialKind::kConcrete, "concrete");
  L.OuterWall({0, 0}, {16, 0}, concrete);
  L.OuterWall({16, 0}, {16, 12}, concrete);
  L.OuterWall({16, 12}, {0, 12}, concrete);
  L.OuterWall({0, 12}, {0, 0}, concrete);
  auto j = [&] { return rng.Uniform(-0.25, 0.25); };
  L.Column({5 + j(), 4 + j()}, {0.6, 0.6}, false);
  L.Column({11 + j(), 4 + j()}, {0.5, 0.5}, true);
  L.Column({5 + j(), 8 + j()}, {0.6, 0.6}, true);
  L.Column({11 + j(), 8 + j()}, {0.7, 0.45}, false);
  // A partition off the south wall with a door, and a free-standing angled wall.
  const int painted = L.WallMaterial(MaterialKind::kPaintedWall, "painted_wall");
  const double px = 14.2 + rng.Uniform(-0.2, 0.2);
  L.Wall({px, 0}, {px, 4.5}, 0.2, 0, 4, painted, -1, {{rng.Uniform(1.2, 3.3), 1.0, 2.1}});
  const double yaw = (25 + rng.Uniform(-5, 5)) * M_PI / 180;
  const Vector2d wc(2.6 + rng.Uniform(-0.2, 0.2), 9.6 + rng.Uniform(-0.2, 0.2));
  const Vector2d wd(std::cos(yaw), std::sin(yaw));
  L.Wall(wc - wd * 1.5, wc + wd * 1.5, 0.2, 0, 2.5, L.WallMaterial(MaterialKind::kBrick, "brick"), -1);
  // Clutter: a pipe run under the north edge of the roof, two pallets, a scissor lift.
  L.PipeRun({1, 12}, {15, 12}, {0, -1}, 0.3, {{3.3, 0.08}, {3.6, 0.12}}, 4.0);
  // Clutter keeps 2.5 m from the columns, so it ends up along the walls.
  if (const auto c = L.Place(1.4, 2.7, {0, 0}, {8, 12}, 0.3)) L.ScissorLift(*c, rng.Chance(0.5) ? M_PI / 2 : -M_PI / 2);
  for (int k = 0; k < 2; ++k) {
    if (const auto c = L.Place(1.3, 1.3, {0, 0}, {16, 12}, 0.4)) L.BoxStack(*c, rng.Uniform(-0.2, 0.2));
  }
}

// The reference facility of the paper: an 80 x 50 x 7 m underground hall with 27 columns.
void Paper(Layout& L, Site& site) {
  SetBounds(site, {0, 0, 0}, {80, 50, 7});
  Rng& rng = L.rng();
  Builder& b = L.builder();
  L.Shell();
  const int concrete = L.WallMaterial(MaterialKind::kConcrete, "concrete");
  const int painted = L.WallMaterial(MaterialKind::kPaintedWall, "painted_wall");
  const int brick = L.WallMaterial(MaterialKind::kBrick, "brick");
  const double H = 7.0;

  // Outer walls (inner faces on the bounds), a loading door in the west wall.
  L.OuterWall({0, 0}, {80, 0}, concrete);
  L.OuterWall({80, 0}, {80, 50}, concrete);
  L.OuterWall({80, 50}, {0, 50}, concrete);
  const double door_y = rng.Uniform(14, 22);
  L.OuterWall({0, 50}, {0, 0}, concrete, {{50 - door_y, 4.0, 4.2}});
  {  // a roller shutter closing the loading door, set into the opening
    const Style shutter = L.Clutter(MaterialKind::kMetal, "metal");
    b.Box({-kOuter * 0.75, door_y}, 0, 4.2, {kOuter / 2, 4.0}, 0, shutter);
  }

  // Two stair cores jutting 3 m into the hall from the south wall, leaving a recess between
  // them: every core adds walls facing west, north and east.
  const double core_x = 36 + rng.Uniform(-1.5, 1.5);
  for (const double x0 : {core_x, core_x + 11}) {
    const double w = 5.0, d = 3.0, t = 0.25;
    L.Wall({x0 + t / 2, 0}, {x0 + t / 2, d}, t, 0, H, concrete, +1);
    L.Wall({x0, d - t / 2}, {x0 + w, d - t / 2}, t, 0, H, concrete, +1, {{rng.Uniform(1.5, 3.5), 1.2, 2.2}});
    L.Wall({x0 + w - t / 2, d}, {x0 + w - t / 2, 0}, t, 0, H, concrete, +1);
  }

  // A brick plant room in the north-west corner, door position varies.
  L.Wall({0, 40.1}, {15, 40.1}, 0.25, 0, H, brick, -1, {{rng.Uniform(3, 12), 1.6, 2.4}});
  L.Wall({15 - 0.125, 40.1}, {15 - 0.125, 50}, 0.25, 0, H, brick, -1, {{rng.Uniform(2.5, 7.5), 1.2, 2.2}});

  // A free-standing angled wall and an L-shaped partition (corner) in the east half.
  const double yaw = (35 + rng.Uniform(-6, 6)) * M_PI / 180;
  const Vector2d ac(24 + rng.Uniform(-1, 1), 31.5 + rng.Uniform(-0.4, 0.4)), ad(std::cos(yaw), std::sin(yaw));
  L.Wall(ac - ad * 3, ac + ad * 3, 0.2, 0, 3.0, painted, +1);
  const Vector2d lc(57 + rng.Uniform(-1, 1), 18.7 + rng.Uniform(-0.3, 0.3));
  L.Wall(lc, lc + Vector2d(6, 0), 0.2, 0, 3.5, painted, +1, {{rng.Uniform(1.5, 4.5), 1.0, 2.1}});
  L.Wall(lc + Vector2d(0.1, 0.1), lc + Vector2d(0.1, 4.5), 0.2, 0, 3.5, painted, -1);

  // 27 columns: a 8 x 3 grid (middle row round), two by the east wall and one pilaster on it.
  auto j = [&] { return rng.Uniform(-0.3, 0.3); };
  for (int row = 0; row < 3; ++row) {
    for (int i = 0; i < 8; ++i) {
      const Vector2d c(10.25 + 8.5 * i + j(), 12.5 * (row + 1) + j());
      const bool round = row == 1;
      const double w = round ? rng.Uniform(0.5, 0.7) : rng.Uniform(0.5, 0.8);
      const double d = round ? w : (i % 3 == 0 ? rng.Uniform(0.4, 0.5) : w);
      L.Column(c, {w, d}, round);
    }
  }
  L.Column({76 + j(), 12.5 + j()}, {0.6, 0.6}, false);
  L.Column({76 + j(), 37.5 + j()}, {0.6, 0.6}, true);
  const double pilaster_y = 25 + rng.Uniform(-2, 2), pilaster = 0.6;
  L.Column({80 - pilaster / 2, pilaster_y}, {pilaster, pilaster}, false);  // back face on the east wall

  // Roof beams over the column rows (x) and the grid lines (y).
  for (int row = 0; row < 3; ++row) b.Box({40, 12.5 * (row + 1)}, H - 0.7, H, {80, 0.4}, 0, L.roof());
  for (int i = 0; i < 8; ++i) b.Box({10.25 + 8.5 * i, 25}, H - 0.5, H, {0.3, 50}, 0, L.roof());

  // A loading dock (raised floor) along the north wall with a ramp up to it.
  const double dock_h = 1.2, dock_x0 = 64;
  b.Box({(dock_x0 + 80) / 2, 47}, 0, dock_h, {80 - dock_x0, 6}, 0, L.ground());
  b.Ramp(dock_x0 - 12, dock_x0, 45, 49.5, dock_h, L.ground());
  L.Claim({{dock_x0 - 12, 44}, {80, 50}});

  // Services: pipes along the north wall, cable trays along the south wall and across the hall.
  L.PipeRun({16, 50}, {79.5, 50}, {0, -1}, 0.35, {{5.2, 0.08}, {5.6, 0.12}, {6.0, 0.15}}, 6.0);
  const double pipe_y = 30.5 + rng.Uniform(-1, 1), tray_y = 19 + rng.Uniform(-1, 1);
  L.Pipe({0.3, pipe_y, 6.1}, {79.7, pipe_y, 6.1}, 0.1);
  L.CableTray({1, 0.6}, {core_x - 0.5, 0.6}, 5.8, 0.45, 3.0);
  L.CableTray({0.3, tray_y}, {79.7, tray_y}, 5.9, 0.45, 4.0);

  // Clutter on the floor: pallets, two scaffold towers, two parked machines.
  const Vector2d lo(0.5, 0.5), hi(79.5, 49.5);
  for (int k = 0; k < 12; ++k) {
    if (const auto c = L.Place(1.3, 1.3, lo, hi, 1.2)) L.BoxStack(*c, rng.Uniform(-0.3, 0.3));
  }
  for (int k = 0; k < 2; ++k) {
    if (const auto c = L.Place(2.7, 1.5, lo, hi, 1.2)) L.Scaffold(*c, rng.Chance(0.5) ? 0 : M_PI / 2, 4.6);
  }
  if (const auto c = L.Place(2.8, 2.8, lo, hi, 1.5)) L.ScissorLift(*c, rng.Uniform(0, M_PI));
  if (const auto c = L.Place(3.4, 3.4, lo, hi, 1.5)) L.Forklift(*c, rng.Uniform(0, 2 * M_PI));
}

// A twin-cell utility tunnel, 100 x 6 x 3.5 m: a dividing wall with four openings, each
// holding a pillar (1.4 m passages either side); pipes in one cell, cable trays in the other.
void Tunnel(Layout& L, Site& site) {
  SetBounds(site, {0, 0, 0}, {100, 6, 3.5});
  Rng& rng = L.rng();
  Builder& b = L.builder();
  L.Shell();
  const int concrete = L.WallMaterial(MaterialKind::kConcrete, "concrete");
  const double H = 3.5, t = 0.3, yc = 3.0;
  L.OuterWall({0, 0}, {100, 0}, concrete);
  L.OuterWall({100, 0}, {100, 6}, concrete);
  L.OuterWall({100, 6}, {0, 6}, concrete);
  L.OuterWall({0, 6}, {0, 0}, concrete);
  std::vector<double> openings;
  for (int k = 1; k <= 4; ++k) openings.push_back(20.0 * k + rng.Uniform(-2, 2));
  constexpr double kOpening = 3.2;
  double from = 0;
  for (std::size_t k = 0; k <= openings.size(); ++k) {
    const double to = k < openings.size() ? openings[k] - kOpening / 2 : 100;
    L.Wall({from, yc}, {to, yc}, t, 0, H, concrete, k % 2 ? 1 : -1);
    if (k < openings.size()) {
      L.Column({openings[k], yc}, k % 2 ? Vector2d(0.5, 0.5) : Vector2d(0.4, 0.6), k % 2 == 1);
      from = openings[k] + kOpening / 2;
    }
  }
  // Cell A (y 0..2.85): three pipes on brackets along the south wall, pumps on the floor.
  L.PipeRun({0.2, 0}, {99.8, 0}, {0, 1}, 0.45, {{0.7, 0.2}, {1.4, 0.15}, {2.1, 0.12}}, 4.0);
  b.Box({50, 0.25}, 0, 0.35, {99.6, 0.5}, 0, L.Clutter(MaterialKind::kConcrete, "concrete_plinth"));
  // Cell B (y 3.15..6): four cable trays on the north wall.
  for (const double z : {0.8, 1.4, 2.0, 2.6}) {
    const Style metal = L.Clutter(MaterialKind::kMetal, "metal");
    b.Box({50, 6 - 0.3}, z, z + 0.08, {99.6, 0.6}, 0, metal);
  }
  for (double x = 2; x < 100; x += 3) {
    b.Box({x, 6 - 0.35}, 0.3, 2.7, {0.06, 0.7}, 0, L.Clutter(MaterialKind::kMetal, "metal"));
  }
  // Pumps and valve boxes narrow cell A to ~1.4 m between the openings; electrical cabinets
  // on the dividing wall narrow cell B to ~1.65 m.
  for (int k = 0; k < 5; ++k) {
    b.Box({10 + 20 * k + rng.Uniform(-4, 4), 1.05}, 0, rng.Uniform(0.8, 1.3), {0.9, 0.7}, 0,
          L.Clutter(MaterialKind::kMachine, "machine"));
  }
  for (int k = 0; k < 4; ++k) {
    b.Box({30 + 20 * k + rng.Uniform(-4, 4), 3.4}, 0, 2.0, {1.0, 0.5}, 0, L.Clutter(MaterialKind::kPaintedWall, "cabinet"));
  }
}

// One side of the hall: its outer wall's start corner, direction and inward normal, and the
// stretches along it (metres from the start) that something already uses.
struct Side {
  Vector2d a, dir, in;
  double length;
  std::vector<std::pair<double, double>> used;
  bool Free(double lo, double hi, double margin) const {
    if (lo < 0.8 || hi > length - 0.8) return false;
    for (const auto& [u0, u1] : used) {
      if (lo - margin < u1 && u0 < hi + margin) return false;
    }
    return true;
  }
  Vector2d At(double u, double depth) const { return a + dir * u + in * depth; }
};

// A building laid out differently on every seed (docs/sites.md "random").
void Random(Layout& L, Site& site) {
  Rng& rng = L.rng();
  Builder& b = L.builder();
  const double X = rng.Uniform(26, 40), Y = rng.Uniform(18, 28), H = rng.Uniform(3.8, 6.0);
  SetBounds(site, {0, 0, 0}, {X, Y, H});
  L.Shell();
  const int concrete = L.WallMaterial(MaterialKind::kConcrete, "concrete");
  const int painted = L.WallMaterial(MaterialKind::kPaintedWall, "painted_wall");
  const int brick = L.WallMaterial(MaterialKind::kBrick, "brick");
  // Sides counter-clockwise from the south, as OuterWall wants them (the hall on the left).
  std::array<Side, 4> sides = {Side{{0, 0}, {1, 0}, {0, 1}, X, {}}, Side{{X, 0}, {0, 1}, {-1, 0}, Y, {}},
                               Side{{X, Y}, {-1, 0}, {0, -1}, X, {}}, Side{{0, Y}, {0, -1}, {1, 0}, Y, {}}};
  auto box3 = [](const Vector2d& lo, const Vector2d& hi, double z0, double z1) {
    return std::pair{Vector3d(std::min(lo.x(), hi.x()), std::min(lo.y(), hi.y()), z0),
                     Vector3d(std::max(lo.x(), hi.x()), std::max(lo.y(), hi.y()), z1)};
  };
  auto feature_box = [&](const std::string& kind, const Vector2d& lo, const Vector2d& hi, double z0, double z1) {
    const auto [l, h] = box3(lo, hi, z0, z1);
    L.Feature(kind, -1, l, h);
  };

  // A raised platform in one corner (a loading dock or stage), reached by a ramp or steps
  // that run along the same outer wall into the hall.
  const bool north = rng.Chance(0.5), east = rng.Chance(0.5);
  Side& dock_side = sides[north ? 2 : 0];
  {
    const double w = rng.Uniform(4, 6.5), d = rng.Uniform(3, 4.5), h = rng.Uniform(0.6, 1.2);
    const double x0 = east ? X - w : 0, y0 = north ? Y - d : 0;
    b.Box({x0 + w / 2, y0 + d / 2}, 0, h, {w, d}, 0, L.ground());
    feature_box("platform", {x0, y0}, {x0 + w, y0 + d}, 0, h);
    const double run_w = rng.Uniform(1.5, 2.2), ry0 = north ? Y - run_w : 0;
    double run = 0;
    if (rng.Chance(0.5)) {
      run = 6 * h;  // a 1:6 ramp
      const double rx0 = east ? x0 - run : x0 + w;
      b.Ramp(rx0, rx0 + run, ry0, ry0 + run_w, h, L.ground(), !east);
      feature_box("ramp", {rx0, ry0}, {rx0 + run, ry0 + run_w}, 0, h);
    } else {
      const int steps = static_cast<int>(std::ceil(h / 0.18));
      const double rise = h / steps, going = 0.3;
      run = steps * going;
      for (int k = 0; k < steps; ++k) {  // step k: k going away from the platform, k rises lower
        const double cx = east ? x0 - (k + 0.5) * going : x0 + w + (k + 0.5) * going;
        b.Box({cx, ry0 + run_w / 2}, 0, h - k * rise, {going, run_w}, 0, L.ground());
      }
      const double rx0 = east ? x0 - run : x0 + w;
      feature_box("steps", {rx0, ry0}, {rx0 + run, ry0 + run_w}, 0, h);
    }
    const double lo = east ? x0 - run : 0, hi = east ? X : w + run;
    L.Claim({{lo, y0 - 0.5}, {hi, y0 + d + 0.5}});
    L.Claim({{lo - 0.5, north ? ry0 - 0.5 : 0}, {hi + 0.5, north ? Y : ry0 + run_w + 0.5}});
    // Along the dock's side (u runs x -> 0 on the north side).
    const double u0 = north ? X - hi : lo, u1 = north ? X - lo : hi;
    dock_side.used.push_back({u0 - 0.5, u1 + 0.5});
    // The corner's other wall: the east side runs along +y, the west side along -y.
    Side& other = sides[east ? 1 : 3];
    const double v0 = east ? y0 : Y - y0 - d;
    other.used.push_back({v0 - 0.5, v0 + d + 0.5});
  }

  // Six zones, 3 x 2. The platform's corner zone holds only it; a partition with a door runs
  // off the other long side in a middle zone; an L-shaped wall, a T-shaped wall and a
  // free-standing wall with a recess go to three of the other four zones.
  const double zw = X / 3, zh = Y / 2;
  const int platform_zone = (east ? 2 : 0) + (north ? 3 : 0), partition_zone = 1 + (north ? 0 : 3);
  {
    Side& side = sides[north ? 0 : 2];
    const double px = X / 2 + rng.Uniform(-zw / 4, zw / 4), length = rng.Uniform(0.45, 0.65) * Y;
    const double t = rng.Uniform(0.15, 0.25);
    const Vector2d start(px, north ? 0 : Y), end(px, north ? length : Y - length);
    const double door = rng.Uniform(1.5, length - 1.5), dw = rng.Uniform(0.9, 1.2);
    const int id = L.Wall(start, end, t, 0, H, painted, +1, {{door, dw, 2.1}});
    L.Feature("partition", id);
    const Vector2d dc = start + (end - start).normalized() * door;
    feature_box("door", dc - Vector2d(t / 2, dw / 2), dc + Vector2d(t / 2, dw / 2), 0, 2.1);
    const double u = north ? px : X - px;
    side.used.push_back({u - 1.5, u + 1.5});
  }
  std::vector<int> zones;
  for (int k = 0; k < 6; ++k) {
    if (k != platform_zone && k != partition_zone) zones.push_back(k);
  }
  for (std::size_t k = zones.size(); k > 1; --k) std::swap(zones[k - 1], zones[rng.Int(0, static_cast<int>(k) - 1)]);
  const std::array<std::string, 4> kinds = {"l_wall", "t_wall", "recess_wall", "open"};
  auto zone_lo = [&](int z) { return Vector2d((z % 3) * zw, (z / 3) * zh); };
  for (std::size_t k = 0; k < zones.size(); ++k) {
    const std::string& kind = kinds[k];
    if (kind == "open") continue;
    const Vector2d lo = zone_lo(zones[k]) + Vector2d::Constant(1.2), hi = zone_lo(zones[k]) + Vector2d(zw, zh) - Vector2d::Constant(1.2);
    const double span = std::min(zw, zh) - 2.4;
    const double height = rng.Chance(0.5) ? H : rng.Uniform(2.4, std::min(3.5, H - 0.5));
    const double t = rng.Uniform(0.2, 0.3);
    const double yaw = rng.Int(0, 3) * M_PI / 2 + (rng.Chance(0.5) ? rng.Uniform(-0.5, 0.5) : 0.0);
    const Vector2d a = Heading(yaw), n(-a.y(), a.x());
    // Shrink until the structure's end points fit in its zone (the margin keeps passages open).
    for (double scale = 1.0; scale > 0.3; scale *= 0.85) {
      std::vector<std::pair<Vector2d, Vector2d>> lines;
      Recess recess;
      if (kind == "l_wall") {
        const double la = scale * rng.Uniform(3, std::max(3.0, 0.75 * span)), lb = scale * rng.Uniform(2.5, std::max(2.5, 0.6 * span));
        const Vector2d corner = (lo + hi) / 2 - (a * la + n * lb) / 2;
        lines = {{corner, corner + a * la}, {corner + (a + n) * t / 2, corner + a * t / 2 + n * lb}};
      } else if (kind == "t_wall") {
        const double lc = scale * rng.Uniform(4, std::max(4.0, 0.9 * span)), ls = scale * rng.Uniform(2.5, std::max(2.5, 0.5 * span));
        const Vector2d c = (lo + hi) / 2 - n * ls / 2, foot = c + a * lc * rng.Uniform(-0.2, 0.2);
        lines = {{c - a * lc / 2, c + a * lc / 2}, {foot + n * t / 2, foot + n * (t / 2 + ls)}};
      } else {
        const double length = scale * rng.Uniform(4.5, std::max(4.5, 0.95 * span));
        const Vector2d c = (lo + hi) / 2;
        lines = {{c - a * length / 2, c + a * length / 2}};
        recess.width = std::min(rng.Uniform(1.2, 2.0), length - 2.4);
        recess.depth = rng.Uniform(0.1, 0.18);
        recess.at = rng.Uniform(1.2 + recess.width / 2, length - 1.2 - recess.width / 2);
      }
      bool fits = true;
      for (const auto& [p, q] : lines) {
        for (const Vector2d& e : {p, q}) fits = fits && (e.array() >= lo.array()).all() && (e.array() <= hi.array()).all();
        for (double f = 0; f <= 1; f += 0.05) fits = fits && !L.Taken(p + f * (q - p), 0.8);
      }
      if (!fits) continue;
      const double thickness = kind == "recess_wall" ? rng.Uniform(0.3, 0.45) : t;
      const int material = kind == "t_wall" ? brick : painted;
      for (std::size_t w = 0; w < lines.size(); ++w) {
        const int id = L.Wall(lines[w].first, lines[w].second, thickness, 0, height, material, w == 0 ? +1 : -1, {},
                              w == 0 ? recess : Recess{});
        L.Feature(kind, id);
      }
      break;
    }
  }

  // Columns: 1-3 per zone (not the platform's), clear of walls and each other, the first
  // three round, rectangular and H-section, then any.
  std::vector<Vector2d> column_xy;
  int placed = 0;
  for (int z = 0; z < 6; ++z) {
    if (z == platform_zone) continue;
    const int count = rng.Int(1, 3);
    for (int c = 0; c < count; ++c) {
      const int pick = placed < 3 ? placed : rng.Int(0, 2);
      const ColumnShape shape = pick == 0 ? ColumnShape::kRound : pick == 1 ? ColumnShape::kRectangular : ColumnShape::kH;
      Vector2d size;
      if (shape == ColumnShape::kRound) size = Vector2d::Constant(rng.Uniform(0.35, 0.8));
      else if (shape == ColumnShape::kH) size = Vector2d(rng.Uniform(0.25, 0.4), rng.Uniform(0.25, 0.4));
      else {
        const double w = rng.Uniform(0.3, 0.9);
        size = Vector2d(w, rng.Chance(0.5) ? w : std::clamp(w * rng.Uniform(0.5, 2.0), 0.3, 0.9));
      }
      const Vector2d lo = zone_lo(z) + Vector2d::Constant(1.5), hi = zone_lo(z) + Vector2d(zw, zh) - Vector2d::Constant(1.5);
      for (int attempt = 0; attempt < 60; ++attempt) {
        const Vector2d p(rng.Uniform(lo.x(), hi.x()), rng.Uniform(lo.y(), hi.y()));
        bool free = L.WallDistance(p) > 1.3 + size.norm() / 2 && !L.Taken(p, 1.0 + size.norm() / 2);
        for (const Vector2d& q : column_xy) free = free && (p - q).norm() > 3.0;
        if (!free) continue;
        const int id = L.Column(p, size, shape);
        L.Feature(shape == ColumnShape::kRound ? "round_column" : shape == ColumnShape::kH ? "h_column" : "rectangular_column", id);
        L.Claim({p - size / 2, p + size / 2});
        column_xy.push_back(p);
        ++placed;
        break;
      }
    }
  }

  // Pilasters: 1-2 on outer walls, back face on the wall.
  const int pilasters = rng.Int(1, 2);
  for (int k = 0, attempt = 0; k < pilasters && attempt < 40; ++attempt) {
    Side& side = sides[rng.Int(0, 3)];
    const double w = rng.Uniform(0.4, 0.7), d = rng.Uniform(0.3, 0.6), u = rng.Uniform(2, side.length - 2);
    if (!side.Free(u - w / 2, u + w / 2, 1.5)) continue;
    const Vector2d c = side.At(u, d / 2);
    if (L.WallDistance(c) < 2.0) continue;
    const Vector2d size = std::abs(side.dir.x()) > 0.5 ? Vector2d(w, d) : Vector2d(d, w);
    const int id = L.Column(c, size, ColumnShape::kRectangular);
    L.Feature("pilaster", id);
    L.Claim({c - size / 2 - Vector2d::Constant(0.3), c + size / 2 + Vector2d::Constant(0.3)});
    column_xy.push_back(c);
    side.used.push_back({u - w / 2, u + w / 2});
    ++k;
  }

  // Openings in the outer walls: a door (or a wide vehicle door) on one side, windows on one
  // or two others.
  std::array<std::vector<Door>, 4> openings;
  auto open = [&](int s, double width, double height, double sill, const std::string& kind) {
    Side& side = sides[s];
    for (int attempt = 0; attempt < 30; ++attempt) {
      const double u = rng.Uniform(1 + width / 2, side.length - 1 - width / 2);
      if (!side.Free(u - width / 2, u + width / 2, 0.6)) continue;
      openings[s].push_back({u, width, height, sill});
      side.used.push_back({u - width / 2, u + width / 2});
      const Vector2d p = side.At(u, 0);
      feature_box(kind, p - side.dir * width / 2 - side.in * kOuter, p + side.dir * width / 2, sill, sill + height);
      return;
    }
  };
  open(rng.Int(0, 3), rng.Uniform(1.0, 3.0), std::min(rng.Uniform(2.1, 3.5), H - 0.6), 0, "door");
  const int first_window = rng.Int(0, 3), window_sides = rng.Int(1, 2);
  for (int k = 0; k < window_sides; ++k) {
    const int s = (first_window + 2 * k) % 4;
    for (int w = rng.Int(1, 3); w > 0; --w) {
      const double sill = rng.Uniform(0.9, 1.2);
      open(s, rng.Uniform(1.0, 2.2), std::min(rng.Uniform(1.0, 1.6), H - sill - 0.5), sill, "window");
    }
  }

  // Against the outer walls: boards (3 cm proud of the face), cabinets, a pipe run.
  auto against = [&](double width, double depth, double margin) -> std::optional<std::pair<Side*, double>> {
    for (int attempt = 0; attempt < 30; ++attempt) {
      Side& side = sides[rng.Int(0, 3)];
      const double u = rng.Uniform(1 + width / 2, side.length - 1 - width / 2);
      if (!side.Free(u - width / 2, u + width / 2, margin) || L.WallDistance(side.At(u, depth)) < 0.3) continue;
      side.used.push_back({u - width / 2, u + width / 2});
      return std::pair{&side, u};
    }
    return std::nullopt;
  };
  for (int k = rng.Int(2, 4); k > 0; --k) {
    const double width = rng.Uniform(1.0, 2.4), thick = rng.Uniform(0.02, 0.04), z0 = rng.Uniform(0.9, 1.2);
    const double height = rng.Uniform(0.8, 1.2);
    if (const auto at = against(width, thick, 0.3)) {
      const Side& side = *at->first;
      const Vector2d c = side.At(at->second, thick / 2);
      b.Box(c, z0, z0 + height, {width, thick}, std::atan2(side.dir.y(), side.dir.x()),
            L.Clutter(MaterialKind::kPaintedWall, "cabinet"));
      feature_box("board", side.At(at->second - width / 2, 0), side.At(at->second + width / 2, thick), z0, z0 + height);
    }
  }
  for (int k = rng.Int(1, 3); k > 0; --k) {
    const double width = rng.Uniform(0.8, 1.6), depth = rng.Uniform(0.4, 0.6), height = rng.Uniform(1.8, 2.2);
    if (const auto at = against(width, depth, 0.3)) {
      const Side& side = *at->first;
      const Vector2d c = side.At(at->second, depth / 2 + 0.02);
      b.Box(c, 0, height, {width, depth}, std::atan2(side.dir.y(), side.dir.x()),
            L.Clutter(MaterialKind::kMachine, "machine"));
      L.Claim({c - Vector2d::Constant(width / 2 + 0.3), c + Vector2d::Constant(width / 2 + 0.3)});
      feature_box("cabinet", side.At(at->second - width / 2, 0), side.At(at->second + width / 2, depth + 0.02), 0, height);
    }
  }
  const int pipe_side = rng.Int(0, 3);
  if (rng.Chance(0.6)) {
    const Side& side = sides[pipe_side];
    L.PipeRun(side.At(0.5, 0), side.At(side.length - 0.5, 0), side.in, 0.3, {{H - 0.5, 0.08}, {H - 0.85, 0.1}}, 4.0);
  }

  // Under the roof: a soffit (a lowered strip along an outer wall, roof) and beams across.
  if (rng.Chance(0.7)) {
    const double depth = rng.Uniform(0.4, std::min(0.8, H - 3.0)), width = rng.Uniform(1.2, 2.5);
    for (int attempt = 0; attempt < 30; ++attempt) {
      const int s = rng.Int(0, 3);
      if (s == pipe_side) continue;
      const Side& side = sides[s];
      const double length = std::min(rng.Uniform(5, 10), side.length - 2), u = rng.Uniform(1 + length / 2, side.length - 1 - length / 2);
      bool free = true;  // nothing may reach up into it
      for (double du = -length / 2; du <= length / 2 + 1e-9; du += 0.25) {
        for (double dv = 0; dv <= width + 0.3; dv += 0.25) free = free && L.WallDistance(side.At(u + du, dv)) > 0.3;
      }
      const auto [lo, hi] = box3(side.At(u - length / 2, 0), side.At(u + length / 2, width), H - depth, H);
      for (const Footprint& f : L.columns_taken()) {
        free = free && !Footprint{lo.head<2>(), hi.head<2>()}.Overlaps(f, 0.3);
      }
      if (!free) continue;
      b.Box(side.At(u, width / 2), H - depth, H, {length, width}, std::atan2(side.dir.y(), side.dir.x()), L.roof());
      L.Feature("soffit", -1, lo, hi);
      break;
    }
  }
  if (rng.Chance(0.5)) {
    for (int k = rng.Int(2, 3); k > 0; --k) {
      const double x = rng.Uniform(2, X - 2), depth = rng.Uniform(0.3, std::min(0.5, H - 3.2));
      b.Box({x, Y / 2}, H - depth, H, {0.3, Y}, 0, L.roof());
      feature_box("beam", {x - 0.15, 0}, {x + 0.15, Y}, H - depth, H);
    }
  }

  // Clutter: a pallet touching a column, more pallets, a scissor lift.
  if (!column_xy.empty()) {
    const SiteInstance* column = nullptr;
    for (const SiteInstance& inst : site.instances) {
      if (inst.label == Label::kColumn && !column) column = &inst;
    }
    const Vector2d c = column->centre.head<2>();
    const double yaw = rng.Int(0, 3) * M_PI / 2;
    const Vector2d dir = Heading(yaw);
    const double reach = std::abs(dir.x()) * column->size.x() / 2 + std::abs(dir.y()) * column->size.y() / 2;
    const Vector2d p = c + dir * (reach + 0.62);
    if (L.WallDistance(p) > 1.0) {
      L.BoxStack(p, yaw);
      feature_box("clutter_at_column", p - Vector2d::Constant(0.6), p + Vector2d::Constant(0.6), 0, 1.0);
      L.Feature("column_in_clutter", column->id);
    }
  }
  const Vector2d lo(0.5, 0.5), hi(X - 0.5, Y - 0.5);
  for (int k = rng.Int(3, 6); k > 0; --k) {
    if (const auto c = L.Place(1.3, 1.3, lo, hi, 0.8)) L.BoxStack(*c, rng.Uniform(-0.3, 0.3));
  }
  if (rng.Chance(0.5)) {
    if (const auto c = L.Place(2.8, 2.8, lo, hi, 1.0)) L.ScissorLift(*c, rng.Uniform(0, M_PI));
  }
  for (int s = 0; s < 4; ++s) L.OuterWall(sides[s].a, sides[s].a + sides[s].dir * sides[s].length, concrete, openings[s]);
}

}  // namespace

std::vector<std::string> SitePresets() { return {"paper", "tunnel", "small", "random"}; }

void SiteOptions::Check() const {
  const auto presets = SitePresets();
  MAVIS_CHECK_INPUT(std::find(presets.begin(), presets.end(), preset) != presets.end(),
                    "site options: preset '{}' is unknown (expected paper, tunnel, small or random)", preset);
  MAVIS_CHECK_INPUT(texture_size >= 64 && texture_size <= 4096 && (texture_size & (texture_size - 1)) == 0,
                    "site options: texture_size {} must be a power of two in 64..4096", texture_size);
  MAVIS_CHECK_INPUT(std::isfinite(max_face_size) && max_face_size >= 0.5,
                    "site options: max_face_size {} must be at least 0.5 m", max_face_size);
}

cv::Mat RenderPlan(const Site& site, double px_per_metre, double cut_height) {
  MAVIS_CHECK_INPUT(px_per_metre > 0 && px_per_metre <= 200, "plan: px_per_metre {} must be in (0, 200]", px_per_metre);
  constexpr int kMargin = 20;
  const Vector3d lo = site.bounds_min, hi = site.bounds_max;
  const int width = static_cast<int>(std::ceil((hi.x() - lo.x()) * px_per_metre)) + 2 * kMargin;
  const int height = static_cast<int>(std::ceil((hi.y() - lo.y()) * px_per_metre)) + 2 * kMargin;
  cv::Mat plan(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  auto to_px = [&](const Eigen::Vector3f& p) {
    return cv::Point(static_cast<int>(std::lround(kMargin + (p.x() - lo.x()) * px_per_metre)),
                     static_cast<int>(std::lround(height - kMargin - (p.y() - lo.y()) * px_per_metre)));
  };
  const SiteMesh& m = site.mesh;
  // Painter's order: lowest faces first, so what stands on the floor covers it.
  std::vector<std::size_t> order;
  for (std::size_t f = 0; f < m.faces.size(); ++f) {
    if (m.face_label[f] == static_cast<int>(Label::kRoof)) continue;
    float zmin = 1e30f;
    for (int k = 0; k < 3; ++k) zmin = std::min(zmin, m.vertices[m.faces[f][k]].z());
    if (zmin < lo.z() + cut_height) order.push_back(f);
  }
  auto top = [&](std::size_t f) {
    return std::max({m.vertices[m.faces[f][0]].z(), m.vertices[m.faces[f][1]].z(), m.vertices[m.faces[f][2]].z()});
  };
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return top(a) < top(b); });
  const cv::Scalar colour[] = {{40, 150, 240}, {200, 200, 200}, {0, 0, 0}, {150, 80, 30}, {60, 160, 40}};
  for (const std::size_t f : order) {
    const cv::Point tri[3] = {to_px(m.vertices[m.faces[f][0]]), to_px(m.vertices[m.faces[f][1]]),
                              to_px(m.vertices[m.faces[f][2]])};
    cv::Scalar c = colour[m.face_label[f]];
    if (m.face_label[f] == static_cast<int>(Label::kGround)) c -= cv::Scalar::all(std::min(80.0, 40.0 * top(f)));
    cv::fillConvexPoly(plan, tri, 3, c, cv::LINE_AA);
  }
  for (const SiteInstance& inst : site.instances) {
    if (inst.label != Label::kColumn) continue;
    const cv::Point p = to_px(Eigen::Vector3f(inst.bbox_max.x(), inst.bbox_max.y(), 0));
    cv::putText(plan, std::to_string(inst.id - kFirstColumnInstance + 1), p + cv::Point(2, -2),
                cv::FONT_HERSHEY_SIMPLEX, 0.35, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  }
  return plan;
}

Site GenerateSite(const SiteOptions& options) {
  options.Check();
  Site site;
  site.preset = options.preset;
  site.seed = options.seed;
  Layout layout(site, options);
  if (options.preset == "paper") Paper(layout, site);
  else if (options.preset == "tunnel") Tunnel(layout, site);
  else if (options.preset == "random") Random(layout, site);
  else Small(layout, site);
  layout.builder().Finish();
  for (nlohmann::json& f : site.features) {  // instance features take their instance's box
    if (f.contains("bbox_min")) continue;
    for (const SiteInstance& inst : site.instances) {
      if (inst.id != f["instance"].get<int>()) continue;
      f["bbox_min"] = {inst.bbox_min.x(), inst.bbox_min.y(), inst.bbox_min.z()};
      f["bbox_max"] = {inst.bbox_max.x(), inst.bbox_max.y(), inst.bbox_max.z()};
    }
  }
  return site;
}

}  // namespace mavis
