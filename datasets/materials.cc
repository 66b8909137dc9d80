// Hand-written procedural textures (no library makes formwork concrete): OpenCV drawing on a
// float canvas plus wrap-around Gaussian noise, so every tile repeats without a seam.
#include "datasets/materials.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <functional>

#include <opencv2/imgproc.hpp>

#include "core/error.h"

namespace mavis {
namespace {

// Draws `draw(offset)` at the wrap-around copies of a primitive within `reach` pixels of
// `at`, so one crossing an edge re-enters on the opposite side.
void DrawWrapped(int size, cv::Point2d at, double reach, const std::function<void(cv::Point2d)>& draw) {
  for (int dy = -1; dy <= 1; ++dy) {
    for (int dx = -1; dx <= 1; ++dx) {
      const cv::Point2d o(dx * size, dy * size), c = at + o;
      if (c.x + reach < 0 || c.y + reach < 0 || c.x - reach > size || c.y - reach > size) continue;
      draw(o);
    }
  }
}

// Gaussian blur with periodic borders (OpenCV's filters do not support BORDER_WRAP).
cv::Mat BlurWrapped(const cv::Mat& image, double sigma) {
  if (sigma <= 0) return image.clone();
  const int pad = std::min(image.rows, static_cast<int>(std::ceil(3 * sigma)) + 1);
  cv::Mat padded, blurred;
  cv::copyMakeBorder(image, padded, pad, pad, pad, pad, cv::BORDER_WRAP);
  cv::GaussianBlur(padded, blurred, cv::Size(0, 0), sigma);
  return blurred(cv::Rect(pad, pad, image.cols, image.rows)).clone();
}

// Periodic bicubic upscaling of a square tile by an integer factor.
cv::Mat UpscaleWrapped(const cv::Mat& small, int size) {
  const int factor = size / small.rows;
  if (factor <= 1) return small.clone();
  constexpr int pad = 2;
  cv::Mat padded, big;
  cv::copyMakeBorder(small, padded, pad, pad, pad, pad, cv::BORDER_WRAP);
  cv::resize(padded, big, cv::Size(), factor, factor, cv::INTER_CUBIC);
  return big(cv::Rect(pad * factor, pad * factor, size, size)).clone();
}

void Normalise(cv::Mat& noise) {
  cv::Scalar mean, stddev;
  cv::meanStdDev(noise, mean, stddev);
  noise = (noise - mean[0]) / std::max(stddev[0], 1e-6);
}

double Uniform(cv::RNG& rng, double a, double b) { return rng.uniform(a, b); }

// Painting on a float canvas kept as three planes (B, G, R) in texture pixels; sizes are
// given in metres of the tile.
class Canvas {
 public:
  Canvas(int size, double metres) : size_(size), metres_(metres) {
    for (auto& c : ch_) c = cv::Mat(size, size, CV_32F, cv::Scalar(0));
  }

  int size() const { return size_; }
  double Px(double metres) const { return metres / metres_ * size_; }
  void Fill(cv::Scalar colour) {
    for (int c = 0; c < 3; ++c) ch_[c].setTo(colour[c]);
  }

  // Adds `amplitude` x noise (the same in B, G, R) of blob size `feature_m`.
  void AddNoise(cv::RNG& rng, double feature_m, double amplitude) {
    AddLayer(TileableNoise(size_, std::max(0.6, Px(feature_m)), rng), cv::Scalar::all(amplitude));
  }
  // Adds a one-channel layer scaled per channel by `tint`.
  void AddLayer(const cv::Mat& layer, cv::Scalar tint) {
    for (int c = 0; c < 3; ++c) cv::scaleAdd(layer, tint[c], ch_[c], ch_[c]);
  }
  // Blends `colour` in where `alpha` (one channel, 0..1) is set.
  void Paint(const cv::Mat& alpha, cv::Scalar colour) {
    for (int c = 0; c < 3; ++c) {
      cv::Mat keep = 1.0f - alpha;
      cv::multiply(ch_[c], keep, ch_[c]);
      cv::scaleAdd(alpha, colour[c], ch_[c], ch_[c]);
    }
  }
  // Draws directly in colour (signs, bricks): `draw` gets one plane and its colour value.
  void Draw(const std::function<void(cv::Mat&, double)>& draw, cv::Scalar colour) {
    for (int c = 0; c < 3; ++c) draw(ch_[c], colour[c]);
  }
  cv::Mat Layer() const { return cv::Mat::zeros(size_, size_, CV_32F); }

  cv::Mat ToBgr8() const {
    cv::Mat merged, out;
    cv::merge(std::vector<cv::Mat>(ch_.begin(), ch_.end()), merged);
    merged.convertTo(out, CV_8UC3);  // saturates
    return out;
  }

 private:
  int size_;
  double metres_;
  std::array<cv::Mat, 3> ch_;
};

// Small dark voids left by air bubbles against the formwork, the most visible grain of concrete.
void AddPores(Canvas& canvas, cv::RNG& rng, double per_m2, double max_radius_m, double darkness) {
  const double area = std::pow(canvas.size() / canvas.Px(1.0), 2);
  const int count = static_cast<int>(per_m2 * area);
  cv::Mat layer = canvas.Layer();
  for (int i = 0; i < count; ++i) {
    const cv::Point2d c(Uniform(rng, 0, canvas.size()), Uniform(rng, 0, canvas.size()));
    // Many small voids, few large ones.
    const double r = std::max(0.8, canvas.Px(0.0008 + std::pow(Uniform(rng, 0, 1), 2) * max_radius_m));
    const double v = -darkness * Uniform(rng, 0.5, 1.0);
    DrawWrapped(canvas.size(), c, 2 * r + 2, [&](cv::Point2d o) {
      cv::circle(layer, c + o, static_cast<int>(std::lround(r)), cv::Scalar(v), cv::FILLED, cv::LINE_AA);
      // The lit upper rim of the void: a small highlight makes the pore read as a hole.
      cv::circle(layer, c + o + cv::Point2d(0, -r * 0.7), std::max(1, static_cast<int>(r * 0.4)),
                 cv::Scalar(-v * 0.35), cv::FILLED, cv::LINE_AA);
    });
  }
  canvas.AddLayer(layer, cv::Scalar::all(1));
}

// Hairline cracks as random walks that wander mostly downwards.
void AddCracks(Canvas& canvas, cv::RNG& rng, int count) {
  cv::Mat layer = canvas.Layer();
  const int n = canvas.size();
  for (int k = 0; k < count; ++k) {
    cv::Point2d p(Uniform(rng, 0, n), Uniform(rng, 0, n));
    double heading = CV_PI / 2 + Uniform(rng, -0.8, 0.8);
    const int steps = rng.uniform(30, 90);
    const double step = std::max(2.0, canvas.Px(0.012));
    for (int s = 0; s < steps; ++s) {
      heading = CV_PI / 2 + std::clamp(heading + Uniform(rng, -0.5, 0.5) - CV_PI / 2, -1.2, 1.2);
      cv::Point2d q = p + step * cv::Point2d(std::cos(heading), std::sin(heading));
      const double depth = -Uniform(rng, 35, 70);
      DrawWrapped(n, p, 4 * step, [&](cv::Point2d o) { cv::line(layer, p + o, q + o, cv::Scalar(depth), 1, cv::LINE_AA); });
      if (rng.uniform(0.0, 1.0) < 0.04) {  // a short branch
        const cv::Point2d b = q + 3 * step * cv::Point2d(std::cos(heading + 0.9), std::sin(heading + 0.9));
        DrawWrapped(n, q, 4 * step, [&](cv::Point2d o) {
          cv::line(layer, q + o, b + o, cv::Scalar(depth * 0.6), 1, cv::LINE_AA);
        });
      }
      // Keep the walk on the tile (the wrapped copies draw what leaves it).
      p = cv::Point2d(std::fmod(q.x + n, n), std::fmod(q.y + n, n));
    }
  }
  canvas.AddLayer(layer, cv::Scalar::all(1));
}

// Water and rust stains: low-frequency blotches plus vertical drip streaks, brownish.
void AddStains(Canvas& canvas, cv::RNG& rng, double strength) {
  const int n = canvas.size();
  cv::Mat blotch = TileableNoise(n, canvas.Px(0.25), rng);
  cv::threshold(blotch, blotch, 0.8, 0, cv::THRESH_TOZERO);
  blotch = BlurWrapped(blotch, std::min(8.0, canvas.Px(0.02)));
  cv::Mat streaks = canvas.Layer();
  const int count = rng.uniform(4, 10);
  for (int i = 0; i < count; ++i) {
    const cv::Point2d a(Uniform(rng, 0, n), Uniform(rng, 0, n));
    const cv::Point2d b = a + cv::Point2d(Uniform(rng, -3, 3), Uniform(rng, 0.2, 0.7) * n);
    const int width = std::max(1, static_cast<int>(canvas.Px(Uniform(rng, 0.005, 0.03))));
    DrawWrapped(n, a, 0.7 * n + 2 * width, [&](cv::Point2d o) {
      cv::line(streaks, a + o, b + o, cv::Scalar(1.0), width, cv::LINE_AA);
    });
  }
  streaks = BlurWrapped(streaks, std::max(1.0, canvas.Px(0.006)));
  cv::scaleAdd(streaks, 0.8, blotch, blotch);
  canvas.AddLayer(blotch, cv::Scalar(-20, -16, -11) * strength);  // BGR: brownish
}

// Formwork: panels of slightly different tone, joints with a fin, tie holes near the corners.
void AddFormwork(Canvas& canvas, cv::RNG& rng, int panels_u, int panels_v, bool tie_holes) {
  const int n = canvas.size();
  cv::Mat tone = canvas.Layer();
  const double pw = static_cast<double>(n) / panels_u, ph = static_cast<double>(n) / panels_v;
  for (int j = 0; j < panels_v; ++j) {
    for (int i = 0; i < panels_u; ++i) {
      cv::rectangle(tone, cv::Rect2d(i * pw, j * ph, pw, ph), cv::Scalar(Uniform(rng, -7, 7)), cv::FILLED);
    }
  }
  cv::Mat layer = canvas.Layer();
  for (int i = 0; i < panels_u; ++i) {
    const int x = static_cast<int>(std::lround(i * pw));
    cv::line(layer, {x, 0}, {x, n}, cv::Scalar(-28), 2);
    cv::line(layer, {x + 2, 0}, {x + 2, n}, cv::Scalar(14), 1);
  }
  for (int j = 0; j < panels_v; ++j) {
    const int y = static_cast<int>(std::lround(j * ph));
    cv::line(layer, {0, y}, {n, y}, cv::Scalar(-28), 2);
    cv::line(layer, {0, y + 2}, {n, y + 2}, cv::Scalar(14), 1);
  }
  if (tie_holes) {
    const int r = std::max(2, static_cast<int>(canvas.Px(0.012)));
    for (int j = 0; j < panels_v; ++j) {
      for (int i = 0; i < panels_u; ++i) {
        for (const auto& f : {cv::Point2d(0.2, 0.25), cv::Point2d(0.8, 0.25), cv::Point2d(0.2, 0.75), cv::Point2d(0.8, 0.75)}) {
          const cv::Point c(static_cast<int>((i + f.x) * pw), static_cast<int>((j + f.y) * ph));
          cv::circle(layer, c, r + 2, cv::Scalar(10), cv::FILLED, cv::LINE_AA);
          cv::circle(layer, c, r, cv::Scalar(-70), cv::FILLED, cv::LINE_AA);
        }
      }
    }
  }
  canvas.AddLayer(BlurWrapped(tone, 2.0), cv::Scalar::all(1));
  canvas.AddLayer(BlurWrapped(layer, 0.7), cv::Scalar::all(1));
}

void Concrete(Canvas& canvas, cv::RNG& rng) {
  canvas.AddNoise(rng, 0.30, 7);
  canvas.AddNoise(rng, 0.05, 6);
  canvas.AddNoise(rng, 0.012, 8);  // aggregate showing through the cement skin
  canvas.AddNoise(rng, 0.005, 9);
  canvas.AddNoise(rng, 0.002, 6);
  AddPores(canvas, rng, 1400, 0.007, 75);
}

// Cast-in-place concrete: grain and pores, formwork panels (`panels_u` x 4 per tile), stains, cracks.
void CastConcrete(Canvas& canvas, cv::RNG& rng, cv::Scalar base, int panels_u, bool tie_holes, double stains,
                  int cracks) {
  canvas.Fill(base);
  Concrete(canvas, rng);
  AddFormwork(canvas, rng, panels_u, 4, tie_holes);
  AddStains(canvas, rng, stains);
  AddCracks(canvas, rng, cracks);
}

void DrawTextCentred(cv::Mat& mask, const std::string& text, cv::Point2d centre, double width_px,
                     int font = cv::FONT_HERSHEY_DUPLEX) {
  int baseline = 0;
  const cv::Size unit = cv::getTextSize(text, font, 1.0, 1, &baseline);
  const double scale = width_px / std::max(1, unit.width);
  const int thickness = std::max(1, static_cast<int>(std::lround(scale * 1.6)));
  const cv::Size s = cv::getTextSize(text, font, scale, thickness, &baseline);
  cv::putText(mask, text, cv::Point(static_cast<int>(centre.x - s.width / 2.0), static_cast<int>(centre.y + s.height / 2.0)),
              font, scale, cv::Scalar(1), thickness, cv::LINE_AA);
}

// Paints `colour` through a mask drawn by `draw` (in texture pixels, value 1).
void PaintShape(Canvas& canvas, cv::Scalar colour, const std::function<void(cv::Mat&)>& draw, double opacity = 1.0) {
  cv::Mat mask = canvas.Layer();
  draw(mask);
  canvas.Paint(opacity == 1.0 ? mask : mask * opacity, colour);
}

void ColumnNumber(Canvas& canvas, cv::RNG& rng, const std::string& text) {
  if (text.empty()) return;
  const cv::Point2d c(kColumnLabelU * canvas.size(), kColumnLabelV * canvas.size());
  const double w = canvas.Px(0.38), h = canvas.Px(0.16);
  // Worn paint: the field shows the concrete through where the noise is low.
  cv::Mat keep = TileableNoise(canvas.size(), std::max(0.7, canvas.Px(0.004)), rng);
  cv::threshold(keep, keep, -1.6, 1.0, cv::THRESH_BINARY);
  cv::Mat field = canvas.Layer();
  cv::rectangle(field, cv::Rect2d(c.x - w / 2, c.y - h / 2, w, h), cv::Scalar(1), cv::FILLED, cv::LINE_AA);
  canvas.Paint(field.mul(keep) * 0.93, cv::Scalar(232, 236, 236));
  cv::Mat ink = canvas.Layer();
  DrawTextCentred(ink, text, c, w * 0.82);
  cv::rectangle(ink, cv::Rect2d(c.x - w / 2 + 4, c.y - h / 2 + 4, w - 8, h - 8), cv::Scalar(1), 2, cv::LINE_AA);
  canvas.Paint(ink.mul(keep) * 0.95, cv::Scalar(25, 25, 28));
}

void Brick(Canvas& canvas, cv::RNG& rng) {
  const int n = canvas.size();
  constexpr int kBricksU = 9, kCourses = 27;  // 225 x 75 mm modules in a 2.025 m tile
  const double bw = static_cast<double>(n) / kBricksU, bh = static_cast<double>(n) / kCourses;
  const double joint = std::max(1.0, canvas.Px(0.010));
  canvas.Fill(cv::Scalar(165, 170, 172));  // mortar
  for (int row = 0; row < kCourses; ++row) {
    const double shift = (row % 2) * bw / 2;
    for (int i = 0; i < kBricksU; ++i) {
      const double tone = Uniform(rng, -25, 25);
      const cv::Scalar colour(55 + tone * 0.5 + Uniform(rng, -8, 8), 75 + tone * 0.8, 150 + tone + Uniform(rng, -10, 10));
      const cv::Rect2d r(i * bw + shift + joint / 2, row * bh + joint / 2, bw - joint, bh - joint);
      DrawWrapped(n, {r.x + r.width / 2, r.y + r.height / 2}, bw, [&](cv::Point2d o) {
        canvas.Draw([&](cv::Mat& plane, double v) {
          cv::rectangle(plane, cv::Rect2d(r.x + o.x, r.y + o.y, r.width, r.height), cv::Scalar(v), cv::FILLED, cv::LINE_AA);
        }, colour);
      });
    }
  }
  canvas.AddNoise(rng, 0.004, 9);
  canvas.AddNoise(rng, 0.0015, 8);
  canvas.AddNoise(rng, 0.3, 6);
  AddPores(canvas, rng, 300, 0.003, 45);
  AddStains(canvas, rng, 0.6);
}

// Signs painted or screwed on a wall: each drawn once, away from the tile edges.
void Signs(Canvas& canvas, cv::RNG& rng) {
  const int n = canvas.size();
  std::vector<cv::Rect2d> placed;
  auto place = [&](double w, double h) {
    for (int attempt = 0; attempt < 50; ++attempt) {
      const cv::Rect2d r(Uniform(rng, 0.05 * n, 0.95 * n - w), Uniform(rng, 0.1 * n, 0.9 * n - h), w, h);
      bool free = true;
      for (const auto& p : placed) free = free && (r & p).area() <= 0;
      if (free) {
        placed.push_back(cv::Rect2d(r.x - 10, r.y - 10, r.width + 20, r.height + 20));
        return r;
      }
    }
    return cv::Rect2d(0.05 * n, 0.1 * n, w, h);
  };
  auto rect = [&](const cv::Rect2d& r, cv::Scalar colour) {
    PaintShape(canvas, colour, [&](cv::Mat& m) { cv::rectangle(m, r, cv::Scalar(1), cv::FILLED, cv::LINE_AA); });
  };
  auto text = [&](const std::string& t, cv::Point2d c, double w, cv::Scalar colour) {
    PaintShape(canvas, colour, [&](cv::Mat& m) { DrawTextCentred(m, t, c, w); });
  };
  const cv::Scalar white(245, 245, 245), black(20, 20, 20);
  std::array<int, 5> kinds = {0, 1, 2, 3, 4};
  for (int i = 4; i > 0; --i) std::swap(kinds[i], kinds[rng.uniform(0, i + 1)]);
  for (int k = 0; k < 3; ++k) {
    switch (kinds[k]) {
      case 0: {  // emergency exit
        const cv::Rect2d r = place(canvas.Px(0.40), canvas.Px(0.15));
        rect(r, cv::Scalar(60, 140, 20));
        text("EXIT", {r.x + r.width * 0.6, r.y + r.height / 2}, r.width * 0.5, white);
        PaintShape(canvas, white, [&](cv::Mat& m) {
          cv::arrowedLine(m, cv::Point2d(r.x + r.width * 0.25, r.y + r.height / 2),
                          cv::Point2d(r.x + r.width * 0.06, r.y + r.height / 2), cv::Scalar(1),
                          std::max(2, static_cast<int>(r.height / 10)), cv::LINE_AA, 0, 0.5);
        });
        break;
      }
      case 1: {  // fire extinguisher
        const cv::Rect2d r = place(canvas.Px(0.20), canvas.Px(0.20));
        rect(r, cv::Scalar(30, 30, 200));
        const cv::Rect2d body(r.x + r.width * 0.38, r.y + r.height * 0.3, r.width * 0.24, r.height * 0.55);
        rect(body, white);
        PaintShape(canvas, white, [&](cv::Mat& m) {
          cv::line(m, cv::Point2d(body.x + body.width / 2, body.y),
                   cv::Point2d(body.x + body.width * 1.3, r.y + r.height * 0.15), cv::Scalar(1),
                   std::max(2, static_cast<int>(r.width / 25)), cv::LINE_AA);
        });
        break;
      }
      case 2: {  // warning triangle
        const cv::Rect2d r = place(canvas.Px(0.25), canvas.Px(0.22));
        const std::vector<cv::Point> tri = {{static_cast<int>(r.x + r.width / 2), static_cast<int>(r.y)},
                                            {static_cast<int>(r.x + r.width), static_cast<int>(r.y + r.height)},
                                            {static_cast<int>(r.x), static_cast<int>(r.y + r.height)}};
        PaintShape(canvas, black, [&](cv::Mat& m) { cv::fillConvexPoly(m, tri, cv::Scalar(1), cv::LINE_AA); });
        const cv::Point2d c(r.x + r.width / 2, r.y + r.height * 0.62);
        std::vector<cv::Point> inner;
        for (const auto& p : tri) inner.push_back(c + (cv::Point2d(p) - c) * 0.75);
        PaintShape(canvas, cv::Scalar(20, 200, 240), [&](cv::Mat& m) { cv::fillConvexPoly(m, inner, cv::Scalar(1), cv::LINE_AA); });
        text("!", {c.x, c.y + r.height * 0.05}, r.width * 0.12, black);
        break;
      }
      case 3: {  // zone marking
        const cv::Rect2d r = place(canvas.Px(0.55), canvas.Px(0.22));
        rect(r, cv::Scalar(140, 70, 20));
        const std::string zone = fmt::format("ZONE {}{}", static_cast<char>('A' + rng.uniform(0, 6)), rng.uniform(1, 9));
        text(zone, {r.x + r.width / 2, r.y + r.height / 2}, r.width * 0.8, cv::Scalar(240, 240, 240));
        break;
      }
      default: {  // a paper notice with lines of text
        const cv::Rect2d r = place(canvas.Px(0.21), canvas.Px(0.30));
        rect(r, cv::Scalar(238, 240, 240));
        text("NOTICE", {r.x + r.width / 2, r.y + r.height * 0.12}, r.width * 0.7, cv::Scalar(30, 30, 30));
        PaintShape(canvas, cv::Scalar(90, 90, 90), [&](cv::Mat& m) {
          for (int line = 0; line < 9; ++line) {
            const double y = r.y + r.height * (0.28 + line * 0.075);
            const double len = r.width * Uniform(rng, 0.5, 0.85);
            cv::line(m, cv::Point2d(r.x + r.width * 0.08, y), cv::Point2d(r.x + r.width * 0.08 + len, y), cv::Scalar(1),
                     1, cv::LINE_AA);
          }
        });
      }
    }
  }
}

void PaintedWall(Canvas& canvas, cv::RNG& rng) {
  constexpr std::array<std::array<double, 3>, 4> kPaints = {
      {{195, 222, 232}, {188, 212, 192}, {205, 206, 200}, {215, 200, 175}}};
  const auto& p = kPaints[rng.uniform(0, static_cast<int>(kPaints.size()))];
  canvas.Fill(cv::Scalar(p[0], p[1], p[2]));
  // Blockwork under the paint: 400 x 200 mm blocks (5 x 10 in a 2 m tile), joints faintly visible.
  const int n = canvas.size();
  cv::Mat joints = canvas.Layer();
  for (int row = 0; row < 10; ++row) {
    const int y = row * n / 10;
    cv::line(joints, {0, y}, {n, y}, cv::Scalar(-9), 2);
    for (int i = 0; i < 5; ++i) {
      const int x = (i * n / 5 + (row % 2) * n / 10) % n;
      cv::line(joints, {x, y}, {x, y + n / 10}, cv::Scalar(-9), 2);
    }
  }
  canvas.AddLayer(BlurWrapped(joints, 1.0), cv::Scalar::all(1));
  canvas.AddNoise(rng, 0.2, 4);
  canvas.AddNoise(rng, 0.004, 6);  // roller stipple over the block texture
  canvas.AddNoise(rng, 0.0015, 4);
  AddPores(canvas, rng, 250, 0.004, 35);
  AddStains(canvas, rng, 0.5);
  Signs(canvas, rng);
  canvas.AddNoise(rng, 0.0012, 3);  // grain over the signs too
}

void WhiteWall(Canvas& canvas, cv::RNG& rng) {
  canvas.Fill(cv::Scalar(236, 238, 238));
  canvas.AddNoise(rng, 0.4, 1.5);
  canvas.AddNoise(rng, 0.003, 0.8);
}

void Floor(Canvas& canvas, cv::RNG& rng) {
  const int n = canvas.size();
  canvas.Fill(cv::Scalar(122, 126, 128));
  canvas.AddNoise(rng, 0.5, 8);  // power-float swirls
  canvas.AddNoise(rng, 0.05, 5);
  canvas.AddNoise(rng, 0.01, 7);
  canvas.AddNoise(rng, 0.004, 7);
  AddPores(canvas, rng, 200, 0.006, 40);
  // Tyre marks: broad dark arcs.
  cv::Mat tyres = canvas.Layer();
  for (int k = 0; k < 3; ++k) {
    const cv::Point2d c(Uniform(rng, 0, n), Uniform(rng, 0, n));
    const double r = Uniform(rng, 0.3, 0.8) * n;
    const double a0 = Uniform(rng, 0, 360);
    DrawWrapped(n, c, 1.2 * r, [&](cv::Point2d o) {
      cv::ellipse(tyres, c + o, cv::Size2d(r, r * 0.7), a0, 0, 70, cv::Scalar(1),
                  std::max(2, static_cast<int>(canvas.Px(0.17))), cv::LINE_AA);
    });
  }
  canvas.AddLayer(BlurWrapped(tyres, std::min(8.0, canvas.Px(0.03))), cv::Scalar(-12, -12, -11));
  AddStains(canvas, rng, 1.2);
  // Markings: a yellow bay line along v, a cross line, and a white arrow; the paint is worn.
  cv::Mat keep = TileableNoise(n, std::max(0.7, canvas.Px(0.01)), rng);
  cv::threshold(keep, keep, -1.2, 0.9, cv::THRESH_BINARY);
  const int line = std::max(2, static_cast<int>(canvas.Px(0.12)));
  cv::Mat paint = canvas.Layer();
  cv::rectangle(paint, cv::Rect(static_cast<int>(0.05 * n), 0, line, n), cv::Scalar(1), cv::FILLED);
  cv::rectangle(paint, cv::Rect(0, static_cast<int>(0.9 * n), static_cast<int>(0.35 * n), line), cv::Scalar(1), cv::FILLED);
  canvas.Paint(paint.mul(keep), cv::Scalar(30, 185, 225));
  const cv::Point2d a(0.62 * n, 0.45 * n);
  const double s = canvas.Px(0.5);
  std::vector<cv::Point> shape;
  for (const auto& q : {cv::Point2d(-0.12, 0.5), cv::Point2d(0.12, 0.5), cv::Point2d(0.12, -0.1), cv::Point2d(0.3, -0.1),
                        cv::Point2d(0, -0.5), cv::Point2d(-0.3, -0.1), cv::Point2d(-0.12, -0.1)}) {
    shape.emplace_back(a + q * s);
  }
  cv::Mat arrow = canvas.Layer();
  cv::fillPoly(arrow, std::vector<std::vector<cv::Point>>{shape}, cv::Scalar(1), cv::LINE_AA);
  canvas.Paint(arrow.mul(keep), cv::Scalar(225, 228, 228));
}

void Roof(Canvas& canvas, cv::RNG& rng) {
  canvas.Fill(cv::Scalar(168, 170, 168));
  Concrete(canvas, rng);
  AddFormwork(canvas, rng, 4, 2, false);
  AddStains(canvas, rng, 0.6);
}

void Metal(Canvas& canvas, cv::RNG& rng) {
  canvas.Fill(cv::Scalar(168, 166, 160));
  // Galvanising spangle: quantised mid-scale noise reads as crystals.
  cv::Mat spangle = TileableNoise(canvas.size(), std::max(0.7, canvas.Px(0.008)), rng);
  spangle.forEach<float>([](float& v, const int*) { v = std::floor(v * 2.0f) / 2.0f; });
  canvas.AddLayer(spangle, cv::Scalar::all(6));
  canvas.AddNoise(rng, 0.002, 4);
  canvas.AddNoise(rng, 0.2, 8);
  AddStains(canvas, rng, 0.7);
}

void Cardboard(Canvas& canvas, cv::RNG& rng) {
  const int n = canvas.size();
  canvas.Fill(cv::Scalar(80, 130, 175));
  canvas.AddNoise(rng, 0.003, 6);
  canvas.AddNoise(rng, 0.1, 8);
  PaintShape(canvas, cv::Scalar(120, 175, 205), [&](cv::Mat& m) {
    cv::rectangle(m, cv::Rect(0, static_cast<int>(0.45 * n), n, static_cast<int>(canvas.Px(0.05))), cv::Scalar(1),
                  cv::FILLED);
  });
  const cv::Scalar ink(30, 40, 60);
  PaintShape(canvas, ink, [&](cv::Mat& m) { DrawTextCentred(m, "FRAGILE", {0.5 * n, 0.25 * n}, 0.5 * n); });
  const std::string lot = fmt::format("LOT {:04d}", rng.uniform(0, 10000));
  PaintShape(canvas, ink, [&](cv::Mat& m) { DrawTextCentred(m, lot, {0.5 * n, 0.75 * n}, 0.4 * n, cv::FONT_HERSHEY_SIMPLEX); });
}

void Machine(Canvas& canvas, cv::RNG& rng) {
  const int n = canvas.size();
  canvas.Fill(cv::Scalar(25, 180, 230));
  canvas.AddNoise(rng, 0.15, 8);
  canvas.AddNoise(rng, 0.003, 5);
  AddStains(canvas, rng, 1.5);
  const std::string name = fmt::format("LIFT {:02d}", rng.uniform(1, 40));
  PaintShape(canvas, cv::Scalar(20, 20, 20), [&](cv::Mat& m) { DrawTextCentred(m, name, {0.5 * n, 0.5 * n}, 0.6 * n); });
  cv::Mat scratches = canvas.Layer();
  for (int i = 0; i < 25; ++i) {
    const cv::Point2d p(Uniform(rng, 0, n), Uniform(rng, 0, n));
    const cv::Point2d d = cv::Point2d(Uniform(rng, -1, 1), Uniform(rng, -1, 1)) * canvas.Px(0.08);
    DrawWrapped(n, p, canvas.Px(0.12), [&](cv::Point2d o) { cv::line(scratches, p + o, p + o + d, cv::Scalar(1), 1, cv::LINE_AA); });
  }
  canvas.AddLayer(scratches, cv::Scalar(-40, -60, -80));
}

}  // namespace

double MetresPerTexture(MaterialKind kind) {
  switch (kind) {
    case MaterialKind::kBrick: return 2.025;
    case MaterialKind::kPaintedWall:
    case MaterialKind::kWhiteWall: return 2.0;
    case MaterialKind::kFloor:
    case MaterialKind::kRoof: return 4.0;
    case MaterialKind::kMetal:
    case MaterialKind::kCardboard:
    case MaterialKind::kMachine: return 1.0;
    case MaterialKind::kConcrete:
    case MaterialKind::kColumn: return 2.048;
  }
  return 2.048;
}

cv::Mat TileableNoise(int size, double feature_px, cv::RNG& rng) {
  MAVIS_CHECK_INPUT(size >= 4 && feature_px > 0, "TileableNoise: size {} and feature {} px must be positive", size,
                    feature_px);
  // Large features are made at a lower resolution and upscaled, which keeps blurs short.
  int factor = 1;
  while (feature_px / factor > 4 && size / (factor * 2) >= 8 && size % (factor * 2) == 0) factor *= 2;
  cv::Mat noise(size / factor, size / factor, CV_32F);
  rng.fill(noise, cv::RNG::NORMAL, 0.0, 1.0);
  noise = BlurWrapped(noise, feature_px / factor);
  noise = UpscaleWrapped(noise, size);
  Normalise(noise);
  return noise;
}

Material MakeMaterial(MaterialKind kind, const std::string& name, int size, std::uint64_t seed, const std::string& text) {
  MAVIS_CHECK_INPUT(size >= 64 && (size & (size - 1)) == 0, "material '{}': texture size {} must be a power of two >= 64",
                    name, size);
  cv::RNG rng(seed * 0x9E3779B97F4A7C15ull + 0x632BE59BD9B4E019ull);
  Material m;
  m.name = name;
  m.metres_per_texture = MetresPerTexture(kind);
  Canvas canvas(size, m.metres_per_texture);
  switch (kind) {
    case MaterialKind::kConcrete: CastConcrete(canvas, rng, {150, 155, 157}, 2, true, 1.0, 3); break;
    case MaterialKind::kColumn:
      CastConcrete(canvas, rng, {158, 162, 163}, 1, false, 0.8, 2);
      ColumnNumber(canvas, rng, text);
      break;
    case MaterialKind::kBrick: Brick(canvas, rng); break;
    case MaterialKind::kPaintedWall: PaintedWall(canvas, rng); break;
    case MaterialKind::kWhiteWall: WhiteWall(canvas, rng); break;
    case MaterialKind::kFloor: Floor(canvas, rng); break;
    case MaterialKind::kRoof: Roof(canvas, rng); break;
    case MaterialKind::kMetal: Metal(canvas, rng); break;
    case MaterialKind::kCardboard: Cardboard(canvas, rng); break;
    case MaterialKind::kMachine: Machine(canvas, rng); break;
  }
  m.texture = canvas.ToBgr8();
  return m;
}

}  // namespace mavis
