#include "core/markup.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>

namespace mavis {

std::string EscapeMarkup(const std::string& s) {
  std::string out;
  out.reserve(s.size());
  for (char c : s) {
    switch (c) {
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '&': out += "&amp;"; break;
      case '"': out += "&quot;"; break;
      default: out += c;
    }
  }
  return out;
}

std::string LineChartSvg(const std::vector<ChartPanel>& panels, const std::string& x_label, double width) {
  const double panel_h = 170, left = 64, right = 20, top = 30, gap = 50;
  const double plot_w = width - left - right;
  double x_lo = INFINITY, x_hi = -INFINITY;
  const auto widen_x = [&](double x) {
    if (std::isfinite(x)) x_lo = std::min(x_lo, x), x_hi = std::max(x_hi, x);
  };
  for (const ChartPanel& p : panels) {
    for (const ChartSeries& s : p.series)
      for (double x : s.x) widen_x(x);
    for (const ChartMarker& m : p.markers) widen_x(m.x);
    for (const ChartBand& b : p.bands) widen_x(b.x0), widen_x(b.x1);
  }
  if (!(x_lo < x_hi)) x_lo = (std::isfinite(x_lo) ? x_lo : 0) - 0.5, x_hi = x_lo + 1;
  const auto x_of = [&](double x) { return left + plot_w * (x - x_lo) / (x_hi - x_lo); };
  const double height = top + panels.size() * (panel_h + gap) - gap + 40;
  std::string s = fmt::format(
      "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{0}\" height=\"{1}\" font-family=\"sans-serif\" font-size=\"12\">\n"
      "<rect width=\"{0}\" height=\"{1}\" fill=\"white\"/>\n",
      width, height);
  for (std::size_t k = 0; k < panels.size(); ++k) {
    const ChartPanel& p = panels[k];
    const double y0 = top + k * (panel_h + gap);
    double lo = p.y_min, hi = p.y_max;
    if (std::isnan(lo) || std::isnan(hi)) {
      double d_lo = INFINITY, d_hi = -INFINITY;
      for (const ChartSeries& series : p.series)
        for (double y : series.y)
          if (std::isfinite(y)) d_lo = std::min(d_lo, y), d_hi = std::max(d_hi, y);
      for (const ChartMarker& m : p.markers)
        if (std::isfinite(m.y)) d_lo = std::min(d_lo, m.y), d_hi = std::max(d_hi, m.y);
      if (!std::isfinite(d_lo)) d_lo = 0, d_hi = 1;
      if (std::isnan(lo)) lo = d_lo >= 0 ? 0 : d_lo;
      if (std::isnan(hi)) hi = d_hi + 0.05 * (d_hi - lo);
    }
    if (!(lo < hi)) hi = lo + 1;
    const auto y_of = [&](double y) { return y0 + panel_h * (1 - (std::clamp(y, lo, hi) - lo) / (hi - lo)); };
    s += fmt::format("<text x=\"{}\" y=\"{}\">{}</text>\n", left, y0 - 8, EscapeMarkup(p.title));
    for (const ChartBand& b : p.bands) {
      const double bx = x_of(b.x0), bw = std::max(1.0, x_of(b.x1) - bx);
      s += fmt::format("<rect x=\"{:.1f}\" y=\"{}\" width=\"{:.1f}\" height=\"{}\" fill=\"#eef2f8\"><title>{}</title></rect>\n",
                       bx, y0, bw, panel_h, EscapeMarkup(b.label));
      if (bw > 7.0 * b.label.size())
        s += fmt::format("<text x=\"{:.1f}\" y=\"{}\" font-size=\"10\" fill=\"#678\">{}</text>\n", bx + 3, y0 + 12,
                         EscapeMarkup(b.label));
    }
    s += fmt::format("<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#888\"/>\n", left, y0,
                     plot_w, panel_h);
    s += fmt::format("<text x=\"{}\" y=\"{}\" text-anchor=\"end\">{:.4g}</text><text x=\"{}\" y=\"{}\" "
                     "text-anchor=\"end\">{:.4g}</text>\n",
                     left - 4, y0 + 4, hi, left - 4, y0 + panel_h + 4, lo);
    if (std::isfinite(p.threshold))
      s += fmt::format("<line x1=\"{}\" x2=\"{}\" y1=\"{:.1f}\" y2=\"{:.1f}\" stroke=\"#d62728\" stroke-dasharray=\"5,4\"/>\n",
                       left, left + plot_w, y_of(p.threshold), y_of(p.threshold));
    for (const ChartSeries& series : p.series) {
      const std::string colour = EscapeMarkup(series.colour);
      const std::size_t n = std::min(series.x.size(), series.y.size());
      std::string pts;
      const auto flush = [&] {
        if (!pts.empty())
          s += fmt::format("<polyline points=\"{}\" fill=\"none\" stroke=\"{}\"/>\n", pts, colour);
        pts.clear();
      };
      for (std::size_t i = 0; i < n; ++i) {
        if (!std::isfinite(series.x[i]) || !std::isfinite(series.y[i])) {
          flush();
          continue;
        }
        if (series.dots)
          s += fmt::format("<circle cx=\"{:.1f}\" cy=\"{:.1f}\" r=\"2.5\" fill=\"{}\"><title>{:.4g}: {:.4g}</title></circle>\n",
                           x_of(series.x[i]), y_of(series.y[i]), colour, series.x[i], series.y[i]);
        else
          pts += fmt::format("{:.1f},{:.1f} ", x_of(series.x[i]), y_of(series.y[i]));
      }
      flush();
    }
    for (const ChartMarker& m : p.markers)
      s += fmt::format("<circle cx=\"{:.1f}\" cy=\"{:.1f}\" r=\"3.5\" fill=\"#d62728\"><title>{}</title></circle>\n",
                       x_of(m.x), y_of(m.y), EscapeMarkup(m.title));
    if (p.series.size() > 1) {
      double lx = left + plot_w;
      for (auto it = p.series.rbegin(); it != p.series.rend(); ++it) {
        lx -= 14 + 7.0 * it->label.size();
        s += fmt::format("<rect x=\"{:.1f}\" y=\"{}\" width=\"10\" height=\"3\" fill=\"{}\"/><text x=\"{:.1f}\" y=\"{}\">{}</text>\n",
                         lx, y0 - 12, EscapeMarkup(it->colour), lx + 13, y0 - 8, EscapeMarkup(it->label));
      }
    }
    // x ticks on every panel at round values: a step of 1, 2 or 5 times a power of ten, about
    // five of them.
    const double raw = (x_hi - x_lo) / 5, magnitude = std::pow(10.0, std::floor(std::log10(raw)));
    const double step = magnitude * (raw / magnitude < 1.5 ? 1 : raw / magnitude < 3 ? 2 : raw / magnitude < 7 ? 5 : 10);
    for (double x = std::ceil(x_lo / step) * step; x <= x_hi + 1e-9 * step; x += step) {
      s += fmt::format("<line x1=\"{0:.1f}\" x2=\"{0:.1f}\" y1=\"{1}\" y2=\"{2}\" stroke=\"#888\"/>"
                       "<text x=\"{0:.1f}\" y=\"{3}\" text-anchor=\"middle\" font-size=\"10\">{4:.4g}</text>\n",
                       x_of(x), y0 + panel_h, y0 + panel_h + 4, y0 + panel_h + 14, std::abs(x) < 1e-9 * step ? 0.0 : x);
    }
  }
  s += fmt::format("<text x=\"{}\" y=\"{}\">{}</text>\n</svg>\n", left, height - 8, EscapeMarkup(x_label));
  return s;
}

}  // namespace mavis
