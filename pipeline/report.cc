#include "pipeline/report.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <sstream>
#include <map>
#include <string>
#include <tuple>
#include <vector>

#include <Eigen/Geometry>
#include <fmt/format.h>

#include "core/error.h"
#include "core/hash.h"
#include "core/fs.h"
#include "core/markup.h"
#include "core/image.h"
#include "core/stats.h"
#include "datasets/tum.h"
#include "pipeline/figures.h"
#include "splatting/gaussians.h"
#include "splatting/sh.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

std::string FormatValue(const nlohmann::json& v) {
  if (v.is_null()) return "—";
  if (v.is_number_float()) return fmt::format("{:.4g}", v.get<double>());
  // Absolute paths (the log, the site) by their last component: the report is read elsewhere.
  if (v.is_string()) {
    const std::string text = v.get<std::string>();
    return EscapeMarkup(!text.empty() && text[0] == '/' ? fs::path(text).filename().string() : text);
  }
  return EscapeMarkup(v.dump());
}

std::string MetricsCell(const nlohmann::json& metrics) {
  std::string cell;
  for (const auto& [name, value] : metrics.items()) {
    if (value.is_structured()) continue;
    cell += fmt::format("<span class=m>{}&nbsp;=&nbsp;{}</span> ", EscapeMarkup(name), FormatValue(value));
  }
  return cell;
}

// Copies up to `limit` files of `dir` whose names end in `suffix` into the report; returns their names.
std::vector<std::string> CopyFigures(const fs::path& dir, const std::string& suffix, std::size_t limit,
                                     const fs::path& report_dir, const std::string& prefix) {
  std::vector<fs::path> found;
  if (fs::exists(dir)) {
    for (const auto& e : fs::recursive_directory_iterator(dir)) {
      const std::string name = e.path().filename().string();
      if (e.is_regular_file() && name.size() >= suffix.size() &&
          name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0) {
        found.push_back(e.path());
      }
    }
  }
  std::sort(found.begin(), found.end());
  std::vector<std::string> names;
  for (std::size_t i = 0; i < found.size() && i < limit; ++i) {
    std::string name = prefix + found[i].filename().string();
    std::replace(name.begin(), name.end(), '/', '_');
    fs::copy_file(found[i], report_dir / name, fs::copy_options::overwrite_existing);
    names.push_back(name);
  }
  return names;
}

// The fly stage's per-instance table: what was scanned and how much of each surface the kept
// frames saw (flight.json's `instances`).
std::string FlightTable(const std::string& id, const nlohmann::json& flight) {
  if (!flight.contains("instances")) return "";
  std::string rows;
  for (const auto& i : flight["instances"]) {
    const auto percent = [&](const char* key) {
      return i.contains(key) ? fmt::format("{:.1f} %", 100 * i[key].get<double>()) : std::string("—");
    };
    rows += fmt::format("<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>\n",
                        FormatValue(i.value("id", nlohmann::json())), FormatValue(i.value("class", nlohmann::json())),
                        i.value("scanned", false) ? "yes" : "no",
                        i.contains("scan") ? fmt::format("{:.1f}", i["scan"].value("length", 0.0)) : "—",
                        i.value("frames", 0), percent("coverage"), percent("coverage_observable"));
  }
  return fmt::format("<h3>{}</h3>\n<p>{} collisions, min clearance {} m, {} s flown.</p>\n"
                     "<table><tr><th>instance</th><th>class</th><th>scanned</th><th>scan (m)</th><th>frames</th>"
                     "<th>coverage</th><th>coverage of the observable</th></tr>\n{}</table>\n",
                     EscapeMarkup(id), FormatValue(flight.value("collisions", nlohmann::json())),
                     FormatValue(flight.value("min_clearance", nlohmann::json())),
                     FormatValue(flight.value("duration", nlohmann::json())), rows);
}

// The triage strip: the thumbnails triage wrote of its dropped frames (thumbs/), each with the
// reason and scores quality.csv gives it.
std::string TriageStrip(const fs::path& dir, const fs::path& report_dir, const std::string& prefix) {
  if (!fs::is_directory(dir / "thumbs") || !fs::exists(dir / "quality.csv")) return "";
  // frame,niqe,niqe_norm,sharpness,relative_sharpness,keep,"reason"
  std::map<std::string, std::string> caption;
  std::istringstream csv(ReadTextFile(dir / "quality.csv"));
  std::string line;
  std::getline(csv, line);
  while (std::getline(csv, line)) {
    std::vector<std::string> f;
    std::size_t at = 0;
    for (int k = 0; k < 6 && at != std::string::npos; ++k) {
      const std::size_t comma = line.find(',', at);
      f.push_back(line.substr(at, comma - at));
      at = comma == std::string::npos ? comma : comma + 1;
    }
    if (f.size() < 6 || f[5] != "0" || at == std::string::npos) continue;
    std::string reason = line.substr(at);
    if (reason.size() >= 2 && reason.front() == '"' && reason.back() == '"') reason = reason.substr(1, reason.size() - 2);
    caption[fmt::format("{:06d}.jpg", std::atoi(f[0].c_str()))] =
        fmt::format("frame {}: {} (NIQE {:.2f}, relative sharpness {:.2f})", f[0], reason, std::atof(f[1].c_str()),
                    std::atof(f[4].c_str()));
  }
  std::vector<fs::path> thumbs;
  for (const auto& e : fs::directory_iterator(dir / "thumbs"))
    if (e.path().extension() == ".jpg") thumbs.push_back(e.path());
  std::sort(thumbs.begin(), thumbs.end());
  std::string out;
  for (const fs::path& t : thumbs) {
    const std::string name = prefix + "thumb_" + t.filename().string();
    fs::copy_file(t, report_dir / name, fs::copy_options::overwrite_existing);
    const auto it = caption.find(t.filename().string());
    const std::string text = it == caption.end() ? t.stem().string() : it->second;
    out += fmt::format("<figure><img src=\"{0}\" alt=\"{1}\" title=\"{1}\"><figcaption>{1}</figcaption></figure>",
                       EscapeMarkup(name), EscapeMarkup(text));
  }
  return out.empty() ? "" : "<p>Dropped frames:</p><div class=strip>" + out + "</div>\n";
}

// Histograms side by side, one panel each: bars of `counts` over [0, top] in `unit`, the title
// with the count, median and p95.
struct HistogramPanel {
  std::string title, unit;
  std::vector<int> counts;
  double top = 0, median = 0, p95 = 0;
  long long n = 0;
};

std::string HistogramsSvg(const std::vector<HistogramPanel>& panels, const std::string& what) {
  const double w = 360, h = 210, left = 40, bottom = 40, top = 40;
  std::string svg = fmt::format(
      "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{}\" height=\"{}\" font-family=\"sans-serif\" "
      "font-size=\"11\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n",
      panels.size() * w, h);
  for (std::size_t k = 0; k < panels.size(); ++k) {
    const HistogramPanel& p = panels[k];
    if (p.counts.empty()) continue;
    const int most = std::max(1, *std::max_element(p.counts.begin(), p.counts.end()));
    const double x0 = k * w + left, plot_w = w - left - 20, plot_h = h - top - bottom;
    const double bar = plot_w / p.counts.size();
    svg += fmt::format("<text x=\"{0}\" y=\"14\" font-weight=\"bold\">{1} ({2})</text>"
                       "<text x=\"{0}\" y=\"28\">{3} {4}: median {5:.3g}, p95 {6:.3g} {2}</text>\n",
                       x0, EscapeMarkup(p.title), EscapeMarkup(p.unit), p.n, EscapeMarkup(what), p.median, p.p95);
    for (std::size_t b = 0; b < p.counts.size(); ++b) {
      const double bh = plot_h * p.counts[b] / most;
      svg += fmt::format("<rect x=\"{:.1f}\" y=\"{:.1f}\" width=\"{:.1f}\" height=\"{:.1f}\" fill=\"#4a7ab8\"><title>{}"
                         " {} in [{:.3g}, {:.3g}] {}</title></rect>\n",
                         x0 + b * bar + 1, top + plot_h - bh, bar - 2, bh, p.counts[b], EscapeMarkup(what),
                         p.top * b / p.counts.size(), p.top * (b + 1) / p.counts.size(), EscapeMarkup(p.unit));
    }
    svg += fmt::format("<line x1=\"{0}\" y1=\"{1}\" x2=\"{2}\" y2=\"{1}\" stroke=\"#333\"/>\n", x0, top + plot_h, x0 + plot_w);
    svg += fmt::format("<text x=\"{}\" y=\"{}\">0</text><text x=\"{}\" y=\"{}\" text-anchor=\"end\">{:.3g} {}</text>\n",
                       x0, top + plot_h + 14, x0 + plot_w, top + plot_h + 14, p.top, EscapeMarkup(p.unit));
    svg += fmt::format("<text x=\"{}\" y=\"{}\" text-anchor=\"end\">{}</text>\n", x0 - 4, top + 10, most);
  }
  return svg + "</svg>\n";
}

// Refine's corrections (metrics "corrections"): how far the frames moved from their priors, as
// two histograms (camera centres in mm, rotations in degrees) with the median and p95 marked.
std::string CorrectionsSvg(const nlohmann::json& c) {
  std::vector<HistogramPanel> panels;
  for (const auto& [title, key, scale, unit] :
       {std::tuple{"camera centre moved", "m", 1000.0, "mm"}, std::tuple{"rotation changed", "deg", 1.0, "deg"}}) {
    const nlohmann::json& hist = c.at(std::string("histogram_") + key);
    panels.push_back({title, unit, hist.at("counts").get<std::vector<int>>(), hist.at("max").get<double>() * scale,
                      c.value(std::string("median_") + key, 0.0) * scale, c.value(std::string("p95_") + key, 0.0) * scale,
                      c.value("frames", 0LL)});
  }
  return HistogramsSvg(panels, "frames");
}

// Refine's reprojection errors before (at the prior poses) and after, in the same bins
// (metrics "reprojection_histograms", "reprojection_prior", "reprojection").
std::string ReprojectionSvg(const nlohmann::json& metrics) {
  const nlohmann::json& h = metrics.at("reprojection_histograms");
  std::vector<HistogramPanel> panels;
  for (const auto& [title, hist_key, stats_key] : {std::tuple{"at the prior poses", "prior", "reprojection_prior"},
                                                   std::tuple{"after refinement", "refined", "reprojection"}}) {
    const nlohmann::json& stats = metrics.value(stats_key, nlohmann::json::object());
    panels.push_back({title, "px", h.at(hist_key).at("counts").get<std::vector<int>>(), h.at(hist_key).at("max").get<double>(),
                      stats.value("median_px", 0.0), stats.value("p95_px", 0.0), stats.value("observations", 0LL)});
  }
  return HistogramsSvg(panels, "observations");
}

// The antimatter15 .splat layout Spark reads: float32 x y z, float32 scale (not log) x3, uint8
// r g b a, uint8 quaternion w x y z as round(q * 128 + 128).
std::string SplatBytes(const Gaussians& g) {
  const auto byte = [](double v) { return static_cast<unsigned char>(std::clamp(std::lround(v), 0L, 255L)); };
  std::string out;
  for (std::size_t i = 0; i < g.size(); ++i) {
    const double alpha = 1.0 / (1.0 + std::exp(-double(g.opacities[i])));
    if (alpha < 1.0 / 255) continue;
    char row[32];
    float f[6];
    for (int k = 0; k < 3; ++k) f[k] = g.means[3 * i + k], f[3 + k] = std::exp(g.log_scales[3 * i + k]);
    std::memcpy(row, f, sizeof(f));
    for (int k = 0; k < 3; ++k) row[24 + k] = byte(255 * (0.5 + sh::kC0 * g.sh_dc[3 * i + k]));
    row[27] = byte(255 * alpha);
    const float* q = &g.rotations[4 * i];
    const double norm = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    for (int k = 0; k < 4; ++k) row[28 + k] = byte(norm > 0 ? q[k] / norm * 128 + 128 : (k == 0 ? 255 : 128));
    out.append(row, sizeof(row));
  }
  return out;
}

// The 5th to 95th percentile box of the means: its centre and half diagonal frame the model.
std::pair<Eigen::Vector3d, double> Framing(const Gaussians& g) {
  Eigen::Vector3d lo, hi;
  for (int axis = 0; axis < 3; ++axis) {
    std::vector<double> v(g.size());
    for (std::size_t i = 0; i < g.size(); ++i) v[i] = g.means[3 * i + axis];
    lo[axis] = Quantile(v, 0.05), hi[axis] = Quantile(v, 0.95);
  }
  return {(lo + hi) / 2, std::max((hi - lo).norm() / 2, 1e-3)};
}

// The train and test views of a refine view set as the viewer takes them.
nlohmann::json ViewerViews(const fs::path& file) {
  const nlohmann::json doc = nlohmann::json::parse(ReadTextFile(file), nullptr, false);
  MAVIS_CHECK_INPUT(doc.is_object() && doc.contains("camera") && doc.contains("train"),
                    "{}: not a view set (expected keys camera, train, test)", file.string());
  nlohmann::json views = nlohmann::json::array();
  try {
    const nlohmann::json& camera = doc["camera"];
    const std::vector<double> params = camera["params"].get<std::vector<double>>();
    MAVIS_CHECK_INPUT(params.size() >= 2 && params[0] > 0 && params[1] > 0, "{}: camera.params needs fx, fy > 0",
                      file.string());
    for (const char* split : {"train", "test"}) {
      for (const nlohmann::json& v : doc.value(split, nlohmann::json::array())) {
        const std::vector<double> p = v.at("world_from_cam").get<std::vector<double>>();
        MAVIS_CHECK_INPUT(p.size() == 7, "{}: {} frame {}: world_from_cam needs 7 values", file.string(), split,
                          v.value("frame", -1));
        const Eigen::Matrix3d r = Eigen::Quaterniond(p[6], p[3], p[4], p[5]).normalized().toRotationMatrix();
        std::vector<double> rotation;
        for (int row = 0; row < 3; ++row)
          for (int col = 0; col < 3; ++col) rotation.push_back(r(row, col));
        views.push_back({{"name", fmt::format("{} {}", split, v.value("image", std::to_string(v.value("frame", -1))))},
                         {"position", {p[0], p[1], p[2]}},
                         {"rotation", rotation},
                         {"fx", params[0]},
                         {"fy", params[1]},
                         {"width", camera.at("width").get<int>()},
                         {"height", camera.at("height").get<int>()}});
      }
    }
  } catch (const nlohmann::json::exception& e) {
    ThrowInput("{}: {}", file.string(), e.what());
  }
  return views;
}

// Each held-out view of a splat stage as its render | truth | error map (renders/, as JPEG:
// a tenth of the PNG's size) with the view's PSNR and SSIM from metrics.json.
std::string HeldOutViews(const fs::path& dir, const nlohmann::json& metrics, const fs::path& report_dir,
                         const std::string& prefix) {
  std::string out;
  for (const nlohmann::json& v : metrics.value("views", nlohmann::json::array())) {
    const std::string view = v.value("view", "");
    const fs::path png = dir / "renders" / (view + ".png");
    if (view.empty() || !fs::exists(png)) continue;
    const std::string name = prefix + "view_" + fs::path(view).filename().string() + ".jpg";
    WriteImage(report_dir / name, ReadImage(png));
    std::string caption = fmt::format("{}: PSNR {} dB, SSIM {}", view, FormatValue(v.value("psnr", nlohmann::json())),
                                      FormatValue(v.value("ssim", nlohmann::json())));
    if (v.contains("psnr_masked"))
      caption += fmt::format("; in the instance's mask {} dB, {}", FormatValue(v["psnr_masked"]),
                             FormatValue(v.value("ssim_masked", nlohmann::json())));
    out += fmt::format("<figure><img src=\"{0}\" alt=\"{1}\"><figcaption>{1}</figcaption></figure>\n",
                       EscapeMarkup(name), EscapeMarkup(caption));
  }
  return out.empty() ? "" : "<p>Held-out views, render | truth | error (|render − truth| × 4):</p>\n<div class=views>" + out + "</div>\n";
}

}  // namespace

nlohmann::json RunReportStage(const StageContext& ctx) {
  struct Result {
    std::string id, type;
    fs::path dir;
    nlohmann::json manifest;
  };
  std::vector<Result> results;
  for (const auto& [id, dir] : ctx.inputs) {
    nlohmann::json manifest = nlohmann::json::parse(ReadTextFile(dir / "manifest.json"));
    const std::string type = manifest.value("type", "");
    results.push_back({id, type, dir, std::move(manifest)});
  }
  // Pipeline order (DESIGN.md), then ids with the shorter first: splat/9 before splat/10.
  static const std::vector<std::string> kOrder = {"site",    "survey", "segment", "plan", "fly",
                                                  "capture", "triage", "refine",  "splat"};
  const auto rank = [&](const Result& r) {
    return std::make_tuple(std::find(kOrder.begin(), kOrder.end(), r.type) - kOrder.begin(), r.id.size(), r.id);
  };
  std::sort(results.begin(), results.end(), [&](const Result& a, const Result& b) { return rank(a) < rank(b); });

  // A stage's input by its role ("plan" of a fly stage), or null when the batch has none.
  const auto input_of = [&](const Result& r, const char* role) -> const Result* {
    const nlohmann::json& inputs = r.manifest.value("inputs", nlohmann::json::object());
    if (!inputs.contains(role)) return nullptr;
    const std::string id = inputs[role].value("stage", "");
    for (const Result& other : results)
      if (other.id == id) return &other;
    return nullptr;
  };
  std::string summary, rows, figures, flights, models;
  double seconds = 0;
  int modelled = 0;
  for (const Result& r : results) {
    const nlohmann::json& metrics = r.manifest["metrics"];
    const auto metric = [&](const char* key) { return FormatValue(metrics.value(key, nlohmann::json())); };
    const double s = r.manifest["timings"].value("seconds", 0.0);
    seconds += s;
    rows += fmt::format("<tr><td>{}</td><td><code>{}</code></td><td>{:.1f}</td><td>{}</td></tr>\n", EscapeMarkup(r.id),
                        EscapeMarkup(r.manifest.value("key", "").substr(0, 12)), s, MetricsCell(metrics));
    std::string prefix = r.id + "_";
    std::replace(prefix.begin(), prefix.end(), '/', '_');
    if (r.type == "site") {
      const nlohmann::json site =
          r.manifest.value("parameters", nlohmann::json::object()).value("site", nlohmann::json::object());
      summary += fmt::format("<li>site: {} (seed {}), {} columns and {} walls generated</li>\n",
                             FormatValue(site.value("preset", nlohmann::json())), FormatValue(site.value("seed", nlohmann::json())),
                             metric("columns"), metric("walls"));
    }
    if (r.type == "segment" && metrics.contains("instances") && metrics["instances"].is_object()) {
      std::string found;
      for (const auto& [cls, n] : metrics["instances"].items()) {
        found += fmt::format("{}{} {}", found.empty() ? "" : ", ", FormatValue(n), EscapeMarkup(cls));
      }
      summary += fmt::format("<li>segmented: {}</li>\n", found);
    }
    if (r.type == "fly") {
      // Figures first: the site from above (with the plan and its segmentation when the batch
      // has them), then tracking over time; the per-instance table beside them.
      const Result* plan = input_of(r, "plan");
      const Result* segment = plan ? input_of(*plan, "segment") : nullptr;
      const std::string site_svg = prefix + "site.svg", tracking_svg = prefix + "tracking.svg";
      const fs::path log = r.dir / "log";
      const std::vector<TimedPose> flown =
          fs::exists(log / "body_gt.tum") ? ReadTum(log / "body_gt.tum") : std::vector<TimedPose>();
      WriteFileAtomic(ctx.out_dir / site_svg,
                      SiteFromAboveSvg(segment ? segment->dir / "segments.ply" : fs::path(),
                                       plan ? nlohmann::json::parse(ReadTextFile(plan->dir / "plan.json")) : nlohmann::json(),
                                       plan ? plan->dir : fs::path(), metrics, flown));
      std::string imgs = fmt::format("<img class=wide src=\"{0}\" alt=\"the site from above\">", EscapeMarkup(site_svg));
      if (!flown.empty() && fs::exists(log / "reference_body.tum")) {
        WriteFileAtomic(ctx.out_dir / tracking_svg, TrackingSvg(flown, ReadTum(log / "reference_body.tum"), metrics));
        imgs += fmt::format("<img class=wide src=\"{0}\" alt=\"tracking error and speed\">", EscapeMarkup(tracking_svg));
      }
      flights += fmt::format("<div class=figs>{}</div>\n", imgs) + FlightTable(r.id, metrics);
      const nlohmann::json coverage = metrics.value("coverage", nlohmann::json::object());
      summary += fmt::format("<li>flight: {} collisions, {} s flown, lowest instance coverage {}</li>\n", metric("collisions"),
                             metric("duration"),
                             coverage.contains("min") ? fmt::format("{:.1f} %", 100 * coverage["min"].get<double>()) : "—");
    }
    if (r.type == "refine" && metrics.contains("corrections") && metrics["corrections"].contains("median_m")) {
      const nlohmann::json& c = metrics["corrections"];
      summary += fmt::format("<li>{}: {} of {} frames refined, pose corrections median {:.1f} mm / {:.3f}°</li>\n",
                             EscapeMarkup(r.id), metric("refined"),
                             metrics.contains("kept_by_triage") ? metric("kept_by_triage") : metric("frames"), 1000 * c.value("median_m", 0.0),
                             c.value("median_deg", 0.0));
    }
    if (r.type == "triage") {
      summary += fmt::format("<li>{}: {} of {} frames kept</li>\n", EscapeMarkup(r.id), metric("kept"), metric("frames"));
    }
    std::vector<std::string> images;
    if (r.type == "triage") images = CopyFigures(r.dir, ".svg", 1, ctx.out_dir, prefix);
    std::string imgs;
    for (const auto& img : images) imgs += fmt::format("<img src=\"{0}\" alt=\"{0}\">", EscapeMarkup(img));
    if (r.type != "splat") {
      const std::string strip = r.type == "triage" ? TriageStrip(r.dir, ctx.out_dir, prefix) : "";
      const nlohmann::json corrections = metrics.value("corrections", nlohmann::json::object());
      if (r.type == "refine" && corrections.value("frames", 0) > 0 && corrections.contains("histogram_m") &&
          corrections.contains("histogram_deg")) {
        const std::string name = prefix + "corrections.svg";
        WriteFileAtomic(ctx.out_dir / name, CorrectionsSvg(corrections));
        imgs += fmt::format("<img src=\"{0}\" alt=\"pose corrections\">", EscapeMarkup(name));
      }
      if (r.type == "refine" && metrics.contains("reprojection_histograms") &&
          metrics["reprojection_histograms"].contains("prior")) {
        const std::string name = prefix + "reprojection.svg";
        WriteFileAtomic(ctx.out_dir / name, ReprojectionSvg(metrics));
        imgs += fmt::format("<img src=\"{0}\" alt=\"reprojection errors before and after\">", EscapeMarkup(name));
      }
      if (!imgs.empty() || !strip.empty())
        figures += fmt::format("<h3>{}</h3>\n<div class=figs>{}</div>\n{}", EscapeMarkup(r.id), imgs, strip);
      continue;
    }
    // A viewer page per model, in viewer/<instance>/ beside the shared script in viewer/assets/.
    const nlohmann::json instance =
        r.manifest.value("parameters", nlohmann::json::object()).value("instance", nlohmann::json::object());
    const std::string name =
        instance.contains("id") ? std::to_string(instance["id"].get<int>()) : prefix.substr(0, prefix.size() - 1);
    ViewerOptions viewer;
    viewer.title = "instance " + name;
    if (instance.contains("class")) viewer.title += " (" + instance["class"].get<std::string>() + ")";
    viewer.views = ViewSetOfModel(r.dir / "model.ply");
    viewer.assets = "../assets";
    if (modelled++ == 0) CopyViewerAssets(ctx.out_dir / "viewer" / "assets");
    WriteViewerPage(r.dir / "model.ply", ctx.out_dir / "viewer" / name, viewer);
    const std::string anchor = EscapeMarkup(name), title = EscapeMarkup(viewer.title);
    const std::string page = fmt::format("viewer/{}/index.html", anchor);
    summary += fmt::format("<li><a href=\"#model-{}\">{}</a>: PSNR {} dB, SSIM {} on {} held-out views, {} Gaussians</li>\n",
                           anchor, title, metric("psnr"), metric("ssim"), metric("test_views"), metric("gaussians"));
    models += fmt::format(
        "<h3 id=\"model-{0}\">{1}</h3>\n<iframe class=viewer src=\"{2}\" loading=\"lazy\" title=\"viewer of {1}\"></iframe>\n"
        "<p><a href=\"{2}\">open the viewer alone</a> (drag to orbit, right-drag to pan, wheel to zoom)</p>\n",
        anchor, title, page);
    if (fs::exists(r.dir / "curve.csv")) {
      const std::string svg = TrainingCurveSvg(r.dir / "curve.csv");
      if (!svg.empty()) {
        WriteFileAtomic(ctx.out_dir / (prefix + "curve.svg"), svg);
        models += fmt::format("<div class=figs><img class=wide src=\"{}\" alt=\"training curve of {}\"></div>\n",
                              EscapeMarkup(prefix + "curve.svg"), title);
      }
    }
    models += HeldOutViews(r.dir, metrics, ctx.out_dir, prefix);
  }
  const std::string html = fmt::format(R"(<!doctype html>
<html><head><meta charset="utf-8"><title>mavis report</title>
<style>body{{font-family:sans-serif;margin:2em;max-width:90em}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:4px 8px;vertical-align:top;text-align:left}}.m{{white-space:nowrap;margin-right:1em}}
.figs img{{max-width:48%;margin:4px;border:1px solid #ddd}}.figs img.wide{{max-width:100%}}
.views{{display:flex;flex-wrap:wrap;gap:8px}}.views figure{{margin:0;font-size:12px}}.views img{{width:480px;max-width:100%}}
.strip{{display:flex;flex-wrap:wrap;gap:6px}}.strip figure{{margin:0;width:160px;font-size:11px}}.strip img{{width:160px}}
iframe.viewer{{width:100%;height:36em;border:1px solid #ccc}}</style></head>
<body><h1>mavis batch report</h1>
<h2>Summary</h2>
<ul>
{}<li>{} stages, {:.1f} s of stage time</li>
</ul>
{}{}{}<h2>Stages</h2>
<p>In pipeline order. Every stage's folder holds its manifest.json with parameters, input keys and outputs.</p>
<table><tr><th>stage</th><th>key</th><th>seconds</th><th>metrics</th></tr>
{}</table>
</body></html>
)",
                                       summary, results.size(), seconds, models.empty() ? "" : "<h2>Models</h2>\n" + models,
                                       flights.empty() ? "" : "<h2>Flight</h2>\n" + flights,
                                       figures.empty() ? "" : "<h2>Figures</h2>\n" + figures, rows);
  WriteFileAtomic(ctx.out_dir / "index.html", html);
  return {{"stages", results.size()}, {"stage_seconds", seconds}, {"models", modelled}};
}

fs::path ViewerAssetsDir() {
  std::vector<fs::path> candidates;
  if (const char* env = std::getenv("MAVIS_WEB_DIR"); env != nullptr && *env != '\0') {
    candidates.push_back(fs::path(env) / "dist");
  } else {
    std::error_code ec;
    const fs::path exe_dir = fs::read_symlink("/proc/self/exe", ec).parent_path();
    candidates = {exe_dir / "web" / "dist", exe_dir.parent_path() / "web" / "dist"};
  }
  std::string looked;
  for (const fs::path& dir : candidates) {
    if (fs::is_regular_file(dir / "viewer.js")) return dir;
    looked += (looked.empty() ? "" : ", ") + dir.string();
  }
  ThrowInput("viewer script web/dist/viewer.js not found (looked in {}); set MAVIS_WEB_DIR to the web/ folder "
             "of the source tree",
             looked);
}

void CopyViewerAssets(const fs::path& dir) {
  const fs::path from = ViewerAssetsDir();
  fs::create_directories(dir);
  for (const char* name : {"viewer.js", "viewer.js.LEGAL.txt"}) {
    WriteFileAtomic(dir / name, ReadTextFile(from / name));
  }
}

fs::path ViewSetOfModel(const fs::path& model) {
  const fs::path result = fs::absolute(model).parent_path();
  if (!fs::is_regular_file(result / "manifest.json")) return {};
  const nlohmann::json m = nlohmann::json::parse(ReadTextFile(result / "manifest.json"), nullptr, false);
  if (!m.is_object() || m.value("type", "") != "splat") return {};
  try {
    const fs::path stage = m.at("stage").get<std::string>();
    fs::path work = result.parent_path();
    for (auto it = stage.begin(); it != stage.end(); ++it) work = work.parent_path();
    const nlohmann::json& refine = m.at("inputs").at("refine");
    const fs::path views = work / refine.at("stage").get<std::string>() / refine.at("key").get<std::string>() / "views" /
                           fmt::format("{}.json", m.at("parameters").at("instance").at("id").get<int>());
    return fs::exists(views) ? views : fs::path();
  } catch (const nlohmann::json::exception&) {
    return {};
  }
}

void ViewerOptions::Check() const {
  MAVIS_CHECK_INPUT(!title.empty(), "viewer options: title is empty");
  const fs::path a(assets);
  MAVIS_CHECK_INPUT(!assets.empty() && a.is_relative() && assets.find(':') == std::string::npos,
                    "viewer options: assets must be a relative URL, got '{}'", assets);
}

void WriteViewerPage(const fs::path& model, const fs::path& dir, const ViewerOptions& options) {
  options.Check();
  const Gaussians g = ReadGaussiansPly(model);
  MAVIS_CHECK_INPUT(g.size() > 0, "{}: the model has no Gaussians", model.string());
  const std::string splat = SplatBytes(g);
  const auto [centre, radius] = Framing(g);
  const nlohmann::json views = options.views.empty() ? nlohmann::json::array() : ViewerViews(options.views);
  const nlohmann::json config = {{"title", options.title},
                                 {"model", "model.js"},
                                 {"gaussians", splat.size() / 32},
                                 {"center", {centre.x(), centre.y(), centre.z()}},
                                 {"radius", radius},
                                 {"views", views},
                                 {"start", views.empty() ? -1 : 0}};
  // '<' only occurs inside JSON strings, where \u003c means the same: a title cannot end the
  // <script> element. Invalid UTF-8 (a file name) becomes U+FFFD.
  std::string config_js;
  for (char c : config.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace)) {
    config_js += c == '<' ? std::string("\\u003c") : std::string(1, c);
  }
  const std::string html = fmt::format(R"(<!doctype html>
<html><head><meta charset="utf-8"><title>{0} · mavis viewer</title>
<style>html,body{{margin:0;height:100%;overflow:hidden;background:#202428;font:13px sans-serif;color:#ddd}}
#canvas{{display:block;width:100%;height:100%}}
#bar{{position:absolute;left:8px;top:8px;right:8px;display:flex;gap:8px;align-items:center}}#bar label{{white-space:nowrap}}
#status{{background:rgba(0,0,0,.5);padding:3px 6px;border-radius:3px}}#status.error{{color:#f66}}</style></head>
<body><canvas id="canvas"></canvas>
<div id="bar"><select id="views" title="camera at a training or held-out view"></select>
<label><input type="checkbox" id="frusta"> cameras</label><span id="status">starting…</span></div>
<noscript>The viewer needs JavaScript.</noscript>
<script>window.MAVIS_VIEW = {1};</script>
<script src="{2}/viewer.js"></script>
</body></html>
)",
                                       EscapeMarkup(options.title), config_js, EscapeMarkup(options.assets));
  fs::create_directories(dir);
  WriteFileAtomic(dir / "model.js", "mavisModel(\"" + Base64(splat) + "\");\n");
  WriteFileAtomic(dir / "index.html", html);
}

}  // namespace mavis
