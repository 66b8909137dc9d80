#include "pipeline/figures.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <map>
#include <sstream>
#include <vector>

#include <Eigen/Core>
#include <fmt/format.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/error.h"
#include "core/fs.h"
#include "core/hash.h"
#include "core/markup.h"
#include "core/ply.h"
#include "core/stats.h"
#include "datasets/site.h"
#include "datasets/tum.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

// Coverage from red (90 % and less) through yellow (95 %, the bar an instance must reach) to
// green (100 %).
std::string CoverageColour(double coverage) {
  const double t = std::clamp((coverage - 0.9) / 0.1, 0.0, 1.0);
  const Eigen::Vector3d red(215, 48, 39), yellow(254, 224, 139), green(26, 152, 80);
  const Eigen::Vector3d c = t < 0.5 ? red + (yellow - red) * (2 * t) : yellow + (green - yellow) * (2 * t - 1);
  return fmt::format("#{:02x}{:02x}{:02x}", int(std::lround(c[0])), int(std::lround(c[1])), int(std::lround(c[2])));
}

// Every n-th pose's x y (a flown path of 100 k poses need not be drawn point by point).
std::vector<Eigen::Vector2d> Thinned(const std::vector<TimedPose>& poses, std::size_t at_most) {
  std::vector<Eigen::Vector2d> out;
  const std::size_t step = std::max<std::size_t>(1, poses.size() / std::max<std::size_t>(1, at_most));
  for (std::size_t i = 0; i < poses.size(); i += step) out.push_back(poses[i].pose.translation.head<2>());
  if (!poses.empty() && (poses.size() - 1) % step != 0) out.push_back(poses.back().pose.translation.head<2>());
  return out;
}

ChartSeries Series(const std::string& label, const std::string& colour) {
  ChartSeries s;
  s.label = label, s.colour = colour;
  return s;
}

}  // namespace

std::string SiteFromAboveSvg(const fs::path& segments_ply, const nlohmann::json& plan, const fs::path& plan_dir,
                             const nlohmann::json& flight, const std::vector<TimedPose>& flown_poses) {
  // What is drawn, in metres.
  std::vector<Eigen::Vector2d> ground, structure;
  if (!segments_ply.empty()) {
    const PlyData ply = ReadPly(segments_ply);
    const PlyElement& v = ply.Require("vertex");
    const std::vector<float> x = v.Get<float>("x"), y = v.Get<float>("y");
    const std::vector<std::uint8_t> label = v.GetWhole<std::uint8_t>("label", segments_ply.string());
    for (std::size_t i = 0; i < x.size(); ++i) {
      if (!std::isfinite(x[i]) || !std::isfinite(y[i]) || label[i] == std::uint8_t(Label::kRoof)) continue;
      (label[i] == std::uint8_t(Label::kGround) ? ground : structure).emplace_back(x[i], y[i]);
    }
  }
  struct Footprint {
    int id;
    std::string cls;
    Eigen::Vector2d centre;
    double length, width, yaw;
    bool round;
  };
  std::vector<Footprint> footprints;
  std::vector<std::pair<std::string, std::vector<Eigen::Vector2d>>> scans;  // instance label, path
  std::vector<std::vector<Eigen::Vector2d>> transits;
  const nlohmann::json order = plan.is_object() ? plan.value("order", nlohmann::json::array()) : nlohmann::json::array();
  for (const nlohmann::json& o : order) {
    const nlohmann::json& i = o.at("instance");
    const std::vector<double> c = i.at("centre").get<std::vector<double>>(), size = i.at("size").get<std::vector<double>>();
    MAVIS_CHECK_INPUT(c.size() == 3 && size.size() == 3, "{}: plan.json instance {} needs a 3-vector centre and size",
                      plan_dir.string(), i.value("id", -1));
    footprints.push_back({i.at("id").get<int>(), i.value("class", ""), {c[0], c[1]}, size[0], size[1],
                          i.value("yaw", 0.0), i.value("round", false)});
    const std::string label = fmt::format("{} {}", footprints.back().cls, footprints.back().id);
    if (o.contains("path") && fs::exists(plan_dir / o["path"].get<std::string>()))
      scans.emplace_back(label, Thinned(ReadTum(plan_dir / o["path"].get<std::string>()), 2000));
    std::vector<Eigen::Vector2d> transit;
    for (const nlohmann::json& p : o.value("transit", nlohmann::json::array()))
      if (p.is_array() && p.size() >= 2) transit.emplace_back(p[0].get<double>(), p[1].get<double>());
    if (transit.size() >= 2) transits.push_back(std::move(transit));
  }
  const std::vector<Eigen::Vector2d> flown = Thinned(flown_poses, 4000);

  // The extent: 0.5 % to 99.5 % of the points (a stray return 20 km out does not shrink the
  // site to a dot), widened to every path and footprint, plus a margin.
  Eigen::Vector2d lo(INFINITY, INFINITY), hi(-INFINITY, -INFINITY);
  const auto widen = [&](const Eigen::Vector2d& p) { lo = lo.cwiseMin(p), hi = hi.cwiseMax(p); };
  const std::vector<Eigen::Vector2d>& cloud = ground.size() > structure.size() ? ground : structure;
  if (cloud.size() > 100) {
    for (int axis = 0; axis < 2; ++axis) {
      std::vector<double> v;
      v.reserve(cloud.size());
      for (const Eigen::Vector2d& p : cloud) v.push_back(p[axis]);
      lo[axis] = Quantile(v, 0.005), hi[axis] = Quantile(v, 0.995);
    }
  }
  for (const Footprint& f : footprints) widen(f.centre);
  for (const auto& [label, path] : scans)
    for (const Eigen::Vector2d& p : path) widen(p);
  for (const Eigen::Vector2d& p : flown) widen(p);
  if (!std::isfinite(lo.x())) lo.setZero(), hi.setOnes();
  lo.array() -= 1.0, hi.array() += 1.0;

  const double plot_w = 900, max_h = 900, left = 30, top = 30;
  const double scale = std::min(plot_w / (hi.x() - lo.x()), max_h / (hi.y() - lo.y()));  // px per metre
  const int w = std::max(1, int(std::ceil((hi.x() - lo.x()) * scale))), h = std::max(1, int(std::ceil((hi.y() - lo.y()) * scale)));
  const auto px = [&](const Eigen::Vector2d& p) {  // y up in the world, down on the page
    return Eigen::Vector2d(left + (p.x() - lo.x()) * scale, top + (hi.y() - p.y()) * scale);
  };

  // The points as an image under the vectors: floor light grey, everything standing darker
  // with the number of points in a pixel.
  cv::Mat density(h, w, CV_32F, cv::Scalar(0)), floor(h, w, CV_8U, cv::Scalar(0));
  for (const Eigen::Vector2d& p : ground) {
    const int c = int((p.x() - lo.x()) * scale), r = int((hi.y() - p.y()) * scale);
    if (c >= 0 && c < w && r >= 0 && r < h) floor.at<std::uint8_t>(r, c) = 1;
  }
  for (const Eigen::Vector2d& p : structure) {
    const int c = int((p.x() - lo.x()) * scale), r = int((hi.y() - p.y()) * scale);
    if (c >= 0 && c < w && r >= 0 && r < h) density.at<float>(r, c) += 1;
  }
  double most = 1;
  cv::minMaxLoc(density, nullptr, &most);
  cv::Mat image(h, w, CV_8UC3, cv::Scalar(255, 255, 255));
  for (int r = 0; r < h; ++r)
    for (int c = 0; c < w; ++c) {
      const float n = density.at<float>(r, c);
      if (n > 0) {
        const auto g = std::uint8_t(200 - 170 * std::log1p(n) / std::log1p(std::max(most, 1.0)));
        image.at<cv::Vec3b>(r, c) = {g, g, g};
      } else if (floor.at<std::uint8_t>(r, c)) {
        image.at<cv::Vec3b>(r, c) = {238, 238, 238};
      }
    }
  std::vector<unsigned char> png;
  cv::imencode(".png", image, png);

  std::map<int, double> coverage_of;
  if (flight.contains("instances") && flight["instances"].is_array())
    for (const nlohmann::json& i : flight["instances"])
      if (i.contains("id") && i["id"].is_number_integer() && i.contains("coverage") && i["coverage"].is_number())
        coverage_of[i["id"].get<int>()] = i["coverage"].get<double>();

  const double width = left + w + 30, height = top + h + 70;
  std::string s = fmt::format(
      "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{0:.0f}\" height=\"{1:.0f}\" font-family=\"sans-serif\" "
      "font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
      "<text x=\"{2}\" y=\"18\" font-weight=\"bold\">The site from above: segmented points, instances coloured by "
      "coverage, planned and flown paths</text>\n"
      "<image x=\"{2}\" y=\"{3}\" width=\"{4}\" height=\"{5}\" href=\"data:image/png;base64,{6}\"/>\n",
      width, height, left, top, w, h,
      Base64(std::string_view(reinterpret_cast<const char*>(png.data()), png.size())));
  const auto polyline = [&](const std::vector<Eigen::Vector2d>& path, const char* style, const std::string& title) {
    std::string pts;
    for (const Eigen::Vector2d& p : path) {
      const Eigen::Vector2d q = px(p);
      pts += fmt::format("{:.1f},{:.1f} ", q.x(), q.y());
    }
    s += fmt::format("<polyline points=\"{}\" fill=\"none\" {}><title>{}</title></polyline>\n", pts, style,
                     EscapeMarkup(title));
  };
  for (const auto& t : transits) polyline(t, "stroke=\"#7b3294\" stroke-width=\"1\" stroke-dasharray=\"2,3\"", "planned transit");
  for (const auto& [label, path] : scans)
    polyline(path, "stroke=\"#2166ac\" stroke-width=\"1.2\" stroke-dasharray=\"6,3\"", "planned scan path of " + label);
  if (!flown.empty()) polyline(flown, "stroke=\"#e66101\" stroke-width=\"1\" opacity=\"0.8\"", "flown path");
  for (const Footprint& f : footprints) {
    const auto it = coverage_of.find(f.id);
    const bool scored = it != coverage_of.end();
    const double coverage = scored ? it->second : 0.0;
    const std::string fill = scored ? CoverageColour(coverage) : "#bbbbbb";
    const std::string title = scored ? fmt::format("{} {}: coverage {:.1f} %", f.cls, f.id, 100 * coverage)
                                     : fmt::format("{} {}: not scored", f.cls, f.id);
    const Eigen::Vector2d c = px(f.centre);
    // Thin walls drawn at least 4 px thick so their colour shows.
    const double length = std::max(4.0, f.length * scale), thick = std::max(4.0, f.width * scale);
    if (f.round) {
      s += fmt::format("<circle cx=\"{:.1f}\" cy=\"{:.1f}\" r=\"{:.1f}\" fill=\"{}\" stroke=\"#222\"><title>{}</title></circle>\n",
                       c.x(), c.y(), length / 2, fill, EscapeMarkup(title));
    } else {
      // The page's y axis points down, so a world yaw turns the other way on it.
      s += fmt::format("<rect x=\"{:.1f}\" y=\"{:.1f}\" width=\"{:.1f}\" height=\"{:.1f}\" fill=\"{}\" stroke=\"#222\" "
                       "transform=\"rotate({:.2f} {:.1f} {:.1f})\"><title>{}</title></rect>\n",
                       c.x() - length / 2, c.y() - thick / 2, length, thick, fill, -f.yaw * 180 / M_PI, c.x(), c.y(),
                       EscapeMarkup(title));
    }
    s += fmt::format("<text x=\"{:.1f}\" y=\"{:.1f}\" font-size=\"10\" fill=\"#000\">{}</text>\n", c.x() + 5, c.y() - 5, f.id);
  }
  // Scale bar and legend under the map.
  const double bar_m = std::pow(10.0, std::floor(std::log10(std::max(1e-3, 150 / scale))));
  const double y = top + h + 25;
  s += fmt::format("<line x1=\"{0}\" y1=\"{1}\" x2=\"{2:.1f}\" y2=\"{1}\" stroke=\"#000\" stroke-width=\"2\"/>"
                   "<text x=\"{0}\" y=\"{3}\">{4:g} m</text>\n",
                   left, y, left + bar_m * scale, y + 14, bar_m);
  const struct {
    const char* style;
    const char* label;
  } legend[] = {{"stroke=\"#2166ac\" stroke-dasharray=\"6,3\"", "planned scan"},
                {"stroke=\"#7b3294\" stroke-dasharray=\"2,3\"", "planned transit"},
                {"stroke=\"#e66101\"", "flown"}};
  double x = left + 180;
  for (const auto& l : legend) {
    s += fmt::format("<line x1=\"{0}\" y1=\"{1}\" x2=\"{2}\" y2=\"{1}\" {3} stroke-width=\"2\"/><text x=\"{4}\" y=\"{5}\">{6}</text>\n",
                     x, y, x + 24, l.style, x + 28, y + 4, l.label);
    x += 130;
  }
  for (double c : {0.9, 0.95, 1.0}) {
    s += fmt::format("<rect x=\"{}\" y=\"{}\" width=\"14\" height=\"10\" fill=\"{}\" stroke=\"#222\"/><text x=\"{}\" y=\"{}\">{:g} %</text>\n",
                     x, y - 5, CoverageColour(c), x + 18, y + 4, 100 * c);
    x += 60;
  }
  s += fmt::format("<text x=\"{}\" y=\"{}\">coverage (grey: not scored)</text>\n", x, y + 4);
  return s + "</svg>\n";
}

std::string TrackingSvg(const std::vector<TimedPose>& body, const std::vector<TimedPose>& reference,
                        const nlohmann::json& flight) {
  MAVIS_CHECK_INPUT(body.size() >= 2 && reference.size() >= 2,
                    "tracking figure: the flown and the reference trajectory need two poses each ({} and {})", body.size(),
                    reference.size());
  // The reference at each flown time, linearly between its samples (both files are in time order).
  std::vector<double> time, error, speed;
  std::size_t j = 0;
  for (std::size_t i = 0; i < body.size(); ++i) {
    const double t = body[i].timestamp;
    while (j + 2 < reference.size() && reference[j + 1].timestamp <= t) ++j;
    const TimedPose &a = reference[j], &b = reference[j + 1];
    const double u = std::clamp((t - a.timestamp) / std::max(1e-12, b.timestamp - a.timestamp), 0.0, 1.0);
    const Eigen::Vector3d ref = a.pose.translation + u * (b.pose.translation - a.pose.translation);
    time.push_back(t);
    error.push_back((body[i].pose.translation - ref).norm());
    const std::size_t k = i == 0 ? 1 : i;
    speed.push_back((body[k].pose.translation - body[k - 1].pose.translation).norm() /
                    std::max(1e-9, body[k].timestamp - body[k - 1].timestamp));
  }
  double sum_sq = 0, worst = 0, fastest = 0;
  for (std::size_t i = 0; i < error.size(); ++i)
    sum_sq += error[i] * error[i], worst = std::max(worst, error[i]), fastest = std::max(fastest, speed[i]);
  // At most 1200 bins: the worst error of a bin (a spike stays visible), the mean speed.
  const std::size_t bins = std::min<std::size_t>(1200, time.size());
  ChartSeries e = Series("error", "#d95f02"), v = Series("speed", "#1b9e77");
  for (std::size_t b = 0; b < bins; ++b) {
    const std::size_t from = b * time.size() / bins, to = (b + 1) * time.size() / bins;
    double bin_worst = 0, bin_speed = 0;
    for (std::size_t i = from; i < to; ++i) bin_worst = std::max(bin_worst, error[i]), bin_speed += speed[i];
    const double t = 0.5 * (time[from] + time[to - 1]);
    e.x.push_back(t), e.y.push_back(100 * bin_worst);
    v.x.push_back(t), v.y.push_back(bin_speed / (to - from));
  }
  std::vector<ChartBand> bands;
  const nlohmann::json instances =
      flight.is_object() ? flight.value("instances", nlohmann::json::array()) : nlohmann::json::array();
  for (const nlohmann::json& i : instances)
    if (i.contains("scan") && i["scan"].contains("start") && i["scan"].contains("end"))
      bands.push_back({i["scan"]["start"].get<double>(), i["scan"]["end"].get<double>(),
                       fmt::format("{} {}", i.value("class", ""), i.value("id", -1))});
  std::vector<ChartPanel> panels(2);
  panels[0].title = fmt::format("tracking error (cm), worst per bin: RMSE {:.2f} cm, max {:.2f} cm",
                                100 * std::sqrt(sum_sq / error.size()), 100 * worst);
  panels[0].series = {e};
  panels[1].title = fmt::format("speed (m/s), max {:.2f} m/s", fastest);
  panels[1].series = {v};
  panels[0].bands = panels[1].bands = bands;
  return LineChartSvg(panels,
                      "flight time (s); shaded: the scan of each instance; error: true body position against the "
                      "reference the tracker followed");
}

std::string TrainingCurveSvg(const fs::path& curve_csv) {
  // iteration,loss,psnr,gaussians,test_psnr,test_psnr_masked (splatting/trainer.cc)
  std::istringstream in(ReadTextFile(curve_csv));
  std::string line;
  std::getline(in, line);
  ChartSeries loss = Series("loss", "#1f77b4"), train = Series("training views (window mean)", "#1f77b4"),
              test = Series("held-out", "#d62728"), masked = Series("held-out, masked", "#2ca02c"),
              gaussians = Series("Gaussians", "#1f77b4");
  test.dots = masked.dots = true;
  while (std::getline(in, line)) {
    std::vector<std::string> f;
    std::istringstream fields(line);
    for (std::string field; std::getline(fields, field, ',');) f.push_back(field);
    if (f.size() < 4) continue;
    const double it = std::atof(f[0].c_str());
    loss.x.push_back(it), loss.y.push_back(std::atof(f[1].c_str()));
    train.x.push_back(it), train.y.push_back(std::atof(f[2].c_str()));
    gaussians.x.push_back(it), gaussians.y.push_back(std::atof(f[3].c_str()));
    if (f.size() > 4 && !f[4].empty()) test.x.push_back(it), test.y.push_back(std::atof(f[4].c_str()));
    if (f.size() > 5 && !f[5].empty()) masked.x.push_back(it), masked.y.push_back(std::atof(f[5].c_str()));
  }
  if (loss.x.empty()) return "";
  std::vector<ChartPanel> panels(3);
  panels[0].title = "training loss ((1 - l) L1 + l D-SSIM), mean per window";
  panels[0].series = {loss};
  ChartPanel& psnr = panels[1];
  psnr.title = "PSNR (dB)";
  psnr.series = {train};
  if (!test.x.empty()) psnr.series.push_back(test);
  if (!masked.x.empty()) psnr.series.push_back(masked);
  double lowest = INFINITY;
  for (const ChartSeries& series : psnr.series)
    for (double y : series.y) lowest = std::min(lowest, y);
  psnr.y_min = std::floor(lowest);
  panels[2].title = "Gaussians";
  panels[2].series = {gaussians};
  return LineChartSvg(panels, "iteration");
}

}  // namespace mavis
