#include "core/markup.h"

#include <cmath>

#include <gtest/gtest.h>

#include "tests/xml_check.h"

namespace mavis {
namespace {

std::size_t Count(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  for (std::size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
  return n;
}

TEST(Markup, EscapesTheFiveXmlSpecials) { EXPECT_EQ(EscapeMarkup("a<b>&\"c"), "a&lt;b&gt;&amp;&quot;c"); }

TEST(LineChart, IsWellFormedWhateverTheLabelsSay) {
  ChartPanel p;
  p.title = "loss < 0.1 & \"good\"";
  ChartSeries s;
  s.label = "a<b";
  s.x = {0, 1, 2}, s.y = {1, 2, 3};
  ChartSeries t = s;
  t.label = "c&d", t.dots = true;
  p.series = {s, t};
  p.markers = {{1, 2, "frame 1: sharpness < 0.6"}};
  p.bands = {{0.5, 1.5, "column <7>"}};
  p.threshold = 2.5;
  const std::string svg = LineChartSvg({p, p}, "x & y");
  EXPECT_EQ(test::XmlError(svg), "");
  EXPECT_NE(svg.find("frame 1: sharpness &lt; 0.6"), std::string::npos);
  EXPECT_EQ(Count(svg, "stroke-dasharray=\"5,4\""), 2u);  // the threshold on both panels
  EXPECT_EQ(Count(svg, "<circle"), 2u * (3 + 1));          // dots and the marker
}

TEST(LineChart, ANonFiniteValueBreaksTheLine) {
  ChartPanel p;
  ChartSeries s;
  s.x = {0, 1, 2, 3, 4}, s.y = {1, 2, NAN, 3, 4};
  p.series = {s};
  const std::string svg = LineChartSvg({p}, "");
  EXPECT_EQ(test::XmlError(svg), "");
  EXPECT_EQ(Count(svg, "<polyline"), 2u);
  EXPECT_EQ(svg.find("nan"), std::string::npos);
}

TEST(LineChart, EmptyAndFlatDataStillDraw) {
  ChartPanel empty, flat;
  ChartSeries s;
  s.x = {5}, s.y = {2};
  flat.series = {s};
  for (const std::string& svg : {LineChartSvg({empty}, ""), LineChartSvg({flat}, "")}) {
    EXPECT_EQ(test::XmlError(svg), "");
    EXPECT_EQ(svg.find("nan"), std::string::npos);
    EXPECT_EQ(svg.find("inf"), std::string::npos);
  }
}

}  // namespace
}  // namespace mavis
