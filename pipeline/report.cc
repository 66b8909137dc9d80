#include "pipeline/report.h"

#include <algorithm>
#include <filesystem>

#include <fmt/format.h>

#include "core/fs.h"
#include "core/markup.h"

namespace mavis {
namespace {
namespace fs = std::filesystem;

std::string FormatValue(const nlohmann::json& v) {
  if (v.is_number_float()) return fmt::format("{:.4g}", v.get<double>());
  if (v.is_string()) return EscapeMarkup(v.get<std::string>());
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

}  // namespace

nlohmann::json RunReportStage(const StageContext& ctx) {
  std::string rows, figures, flights;
  int stages = 0;
  double seconds = 0;
  for (const auto& [id, dir] : ctx.inputs) {
    const nlohmann::json manifest = nlohmann::json::parse(ReadTextFile(dir / "manifest.json"));
    const double s = manifest["timings"].value("seconds", 0.0);
    seconds += s;
    ++stages;
    rows += fmt::format("<tr><td>{}</td><td><code>{}</code></td><td>{:.1f}</td><td>{}</td></tr>\n", EscapeMarkup(id),
                        manifest.value("key", "").substr(0, 12), s, MetricsCell(manifest["metrics"]));
    std::string prefix = id + "_";
    std::replace(prefix.begin(), prefix.end(), '/', '_');
    const std::string type = manifest.value("type", "");
    if (type == "fly") flights += FlightTable(id, manifest["metrics"]);
    std::vector<std::string> images;
    if (type == "triage") images = CopyFigures(dir, ".svg", 1, ctx.out_dir, prefix);
    if (type == "splat") images = CopyFigures(dir / "renders", ".png", 3, ctx.out_dir, prefix);
    if (!images.empty()) {
      figures += fmt::format("<h3>{}</h3>\n<div class=figs>", EscapeMarkup(id));
      for (const auto& img : images) figures += fmt::format("<img src=\"{}\" alt=\"{}\">", img, EscapeMarkup(img));
      figures += "</div>\n";
    }
  }
  const std::string html = fmt::format(R"(<!doctype html>
<html><head><meta charset="utf-8"><title>mavis report</title>
<style>body{{font-family:sans-serif;margin:2em;max-width:90em}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:4px 8px;vertical-align:top;text-align:left}}.m{{white-space:nowrap;margin-right:1em}}
.figs img{{max-width:48%;margin:4px;border:1px solid #ddd}}</style></head>
<body><h1>mavis batch report</h1>
<p>{} stages, {:.1f} s of stage time. Every stage's folder holds its manifest.json with parameters, input keys and outputs.</p>
<table><tr><th>stage</th><th>key</th><th>seconds</th><th>metrics</th></tr>
{}</table>
{}<h2>Figures</h2>
{}</body></html>
)",
                                       stages, seconds, rows, flights.empty() ? "" : "<h2>Flight</h2>\n" + flights,
                                       figures);
  WriteFileAtomic(ctx.out_dir / "index.html", html);
  return {{"stages", stages}, {"stage_seconds", seconds}};
}

}  // namespace mavis
