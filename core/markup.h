// Text placed in HTML and SVG pages (the report, triage's figure) and the line charts they show.
#pragma once

#include <limits>
#include <string>
#include <vector>

namespace mavis {

// `s` with < > & " escaped, for element text and attribute values.
std::string EscapeMarkup(const std::string& s);

// One line of a chart through (x[i], y[i]); a non-finite y breaks the line there.
struct ChartSeries {
  std::string label;  // in the panel's legend when it has several series
  std::string colour = "#1f77b4";
  std::vector<double> x, y;
  bool dots = false;  // a dot per point instead of a line (sparse samples)
};

// A point marked in red, its title shown on hover (a dropped frame).
struct ChartMarker {
  double x = 0, y = 0;
  std::string title;
};

// A shaded x interval with a label (a scan of one instance).
struct ChartBand {
  double x0 = 0, x1 = 0;
  std::string label;
};

struct ChartPanel {
  std::string title;
  std::vector<ChartSeries> series;
  std::vector<ChartMarker> markers;
  std::vector<ChartBand> bands;
  double threshold = std::numeric_limits<double>::quiet_NaN();  // a dashed red line when finite
  // The y range; NaN takes it from the data (0 to the largest value when every value is >= 0).
  double y_min = std::numeric_limits<double>::quiet_NaN(), y_max = std::numeric_limits<double>::quiet_NaN();
};

// Panels stacked over one shared x axis as a standalone SVG document, `x_label` under the
// last panel. Every string is escaped here; callers pass plain text.
std::string LineChartSvg(const std::vector<ChartPanel>& panels, const std::string& x_label, double width = 960);

}  // namespace mavis
