// The SVG plot writer: nice ticks, log axes, escaping, and that every series' element holds
// exactly the points it reports (the browser test in tests/client relies on that contract).
#include "core/report/svg_plot.h"

// GCC 12 with -fsanitize=address,undefined -O2 reports a false -Wmaybe-uninitialized inside
// libstdc++'s <regex> (the std::function of its automaton states); the ASan tier builds with
// -Werror. The warning is about the library's code, not ours.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <regex>
#include <string>

#include "core/report/html_report.h"

namespace accelpos::report {
namespace {

// Tick values are k × step computed in double: equal to the decimal value within a few ulps.
constexpr double kTickTolerance = 1e-12;

// The element of series `name` (by its data-name attribute).
std::string SeriesElement(const std::string& svg, const std::string& name) {
  const std::string key = "data-name=\"" + name + "\"";
  const auto at = svg.find(key);
  if (at == std::string::npos) return {};
  const auto begin = svg.rfind('<', at);
  const auto end = svg.find('>', at);
  return svg.substr(begin, end - begin + 1);
}

int DataPoints(const std::string& element) {
  std::smatch m;
  if (!std::regex_search(element, m, std::regex("data-points=\"(\\d+)\""))) return -1;
  return std::stoi(m[1]);
}

int CountChar(const std::string& s, char c) {
  return static_cast<int>(std::count(s.begin(), s.end(), c));
}

std::string PathD(const std::string& element) {
  std::smatch m;
  if (!std::regex_search(element, m, std::regex(" d=\"([^\"]*)\""))) return {};
  return m[1];
}

TEST(NiceLinearTicks, StepsAreOneTwoOrFiveTimesAPowerOfTen) {
  const Ticks t = NiceLinearTicks(0.013, 0.987, 5);
  EXPECT_DOUBLE_EQ(t.step, 0.2);
  EXPECT_DOUBLE_EQ(t.lo, 0.0);
  EXPECT_DOUBLE_EQ(t.hi, 1.0);
  ASSERT_EQ(t.values.size(), 6u);
  EXPECT_THAT(t.labels, ::testing::ElementsAre("0.0", "0.2", "0.4", "0.6", "0.8", "1.0"));
  for (std::size_t i = 0; i < t.values.size(); ++i) {
    EXPECT_NEAR(t.values[i], 0.2 * static_cast<double>(i), kTickTolerance);
  }
}

TEST(NiceLinearTicks, NegativeRangesAndNoMinusZero) {
  const Ticks t = NiceLinearTicks(-43.0, 71.0, 5);
  EXPECT_DOUBLE_EQ(t.step, 20.0);
  EXPECT_DOUBLE_EQ(t.lo, -60.0);
  EXPECT_DOUBLE_EQ(t.hi, 80.0);
  EXPECT_THAT(t.labels, ::testing::Contains("0"));
  EXPECT_THAT(t.labels, ::testing::Not(::testing::Contains("-0")));
  EXPECT_EQ(t.labels.front(), "-60");
}

TEST(NiceLinearTicks, WithoutExtensionKeepsOnlyTicksInside) {
  const Ticks t = NiceLinearTicks(0.13, 0.97, 5, /*extend=*/false);
  EXPECT_DOUBLE_EQ(t.lo, 0.13);
  EXPECT_DOUBLE_EQ(t.hi, 0.97);
  for (double v : t.values) {
    EXPECT_GE(v, 0.13);
    EXPECT_LE(v, 0.97);
  }
  EXPECT_THAT(t.labels, ::testing::ElementsAre("0.2", "0.4", "0.6", "0.8"));
}

TEST(NiceLinearTicks, ADegenerateRangeIsWidened) {
  const Ticks t = NiceLinearTicks(3.0, 3.0, 5);
  EXPECT_LT(t.lo, 3.0);
  EXPECT_GT(t.hi, 3.0);
  EXPECT_GE(t.values.size(), 3u);
}

TEST(FormatLinearTick, DecimalsFollowTheStep) {
  EXPECT_EQ(FormatLinearTick(0.3000000000000004, 0.1), "0.3");
  EXPECT_EQ(FormatLinearTick(0.004, 0.002), "0.004");
  EXPECT_EQ(FormatLinearTick(1500.0, 500.0), "1500");
  EXPECT_EQ(FormatLinearTick(2e-5, 1e-5), "2e-05");
}

TEST(LogTicks, WideRangesLabelDecades) {
  const Ticks t = LogTicks(3e-4, 2.0);
  EXPECT_DOUBLE_EQ(t.lo, 1e-4);
  EXPECT_DOUBLE_EQ(t.hi, 10.0);
  EXPECT_THAT(t.labels, ::testing::ElementsAre("10^-4", "10^-3", "10^-2", "10^-1", "10^0", "10^1"));
  // 2…9 × each decade below the top one as unlabelled minor ticks.
  EXPECT_EQ(t.minor.size(), 5u * 8u);
}

TEST(LogTicks, NarrowRangesLabelOneTwoFive) {
  const Ticks t = LogTicks(0.15, 0.8);
  EXPECT_DOUBLE_EQ(t.lo, 0.1);
  EXPECT_DOUBLE_EQ(t.hi, 1.0);
  EXPECT_THAT(t.labels, ::testing::ElementsAre("0.1", "0.2", "0.5", "1"));
}

TEST(LogTicks, VeryWideRangesThinTheLabels) {
  const Ticks t = LogTicks(1e-12, 1e8);
  EXPECT_LE(t.values.size(), 9u);
  EXPECT_GE(t.values.size(), 5u);
}

TEST(EscapeXml, ReplacesMarkupCharacters) {
  EXPECT_EQ(EscapeXml(R"(a<b & "c" > 'd')"), "a&lt;b &amp; &quot;c&quot; &gt; &#39;d&#39;");
  EXPECT_EQ(EscapeXml("plain"), "plain");
}

PlotSpec LinePlot(int n) {
  PlotSpec p;
  p.id = "t";
  p.title = "test";
  Series s;
  s.name = "line";
  for (int i = 0; i < n; ++i) {
    s.x.push_back(i);
    s.y.push_back(std::sin(0.1 * i));
  }
  p.series.push_back(s);
  return p;
}

TEST(RenderSvg, ALinePathHasOneCommandPerPoint) {
  auto r = RenderSvg(LinePlot(123));
  ASSERT_TRUE(r.ok()) << r.status().message();
  const std::string el = SeriesElement(r->svg, "line");
  EXPECT_EQ(DataPoints(el), 123);
  const std::string d = PathD(el);
  EXPECT_EQ(CountChar(d, 'M') + CountChar(d, 'L'), 123);
  EXPECT_EQ(CountChar(d, 'M'), 1);
  EXPECT_EQ(r->total_points, 123);
}

TEST(RenderSvg, NonFiniteValuesSplitTheLineAndAreNotCounted) {
  PlotSpec p = LinePlot(10);
  p.series[0].y[4] = std::numeric_limits<double>::quiet_NaN();
  auto r = RenderSvg(p);
  ASSERT_TRUE(r.ok());
  const std::string d = PathD(SeriesElement(r->svg, "line"));
  EXPECT_EQ(r->series_points[0], 9);
  EXPECT_EQ(CountChar(d, 'M'), 2);
  EXPECT_EQ(CountChar(d, 'L'), 7);
}

TEST(RenderSvg, LogAxesSkipNonPositiveValuesAndLabelDecades) {
  PlotSpec p;
  p.id = "log";
  p.x.scale = AxisScale::kLog10;
  p.y.scale = AxisScale::kLog10;
  Series s;
  s.name = "adev";
  s.kind = SeriesKind::kPoints;
  s.x = {0.0, 1e-3, 1e-2, 1e-1, 1.0};
  s.y = {1.0, 1e-2, 3e-3, 1e-3, -1.0};
  p.series.push_back(s);
  auto r = RenderSvg(p);
  ASSERT_TRUE(r.ok());
  const std::string svg = r->svg;
  EXPECT_EQ(r->series_points[0], 3);  // x = 0 and y = −1 have no log position
  const auto g_begin = svg.find("class=\"series points\"");
  const auto g_end = svg.find("</g>", g_begin);
  int circles = 0;
  for (auto at = svg.find("<circle", g_begin); at < g_end; at = svg.find("<circle", at + 1)) {
    ++circles;
  }
  EXPECT_EQ(circles, 3);
  EXPECT_THAT(svg, ::testing::HasSubstr(
                       R"(class="tick-label x" x="78.0" y="330.0" text-anchor="middle">10<tspan)"));
  EXPECT_EQ(r->x_ticks.lo, 1e-3);
  EXPECT_EQ(r->y_ticks.hi, 1e-2);
}

TEST(RenderSvg, BandsAndErrorBarsHaveTheirPointCounts) {
  PlotSpec p;
  p.id = "b";
  Series band;
  band.name = "band";
  band.kind = SeriesKind::kBand;
  Series bars;
  bars.name = "bars";
  bars.kind = SeriesKind::kErrorBars;
  for (int i = 0; i < 7; ++i) {
    for (Series* s : {&band, &bars}) {
      s->x.push_back(i);
      s->y_lo.push_back(i - 0.5);
      s->y_hi.push_back(i + 0.5);
    }
  }
  Series marks;
  marks.name = "marks";
  marks.kind = SeriesKind::kMarkers;
  marks.x = {1.5, 3.5};
  p.series = {band, bars, marks};
  auto r = RenderSvg(p);
  ASSERT_TRUE(r.ok());
  const std::string bd = PathD(SeriesElement(r->svg, "band"));
  EXPECT_EQ(CountChar(bd, 'M') + CountChar(bd, 'L'), 2 * 7);  // upper edge, then lower edge
  EXPECT_EQ(CountChar(bd, 'Z'), 1);
  const std::string ed = PathD(SeriesElement(r->svg, "bars"));
  EXPECT_EQ(CountChar(ed, 'M'), 7);
  EXPECT_EQ(CountChar(ed, 'L'), 7);
  EXPECT_EQ(DataPoints(SeriesElement(r->svg, "marks")), 2);
  EXPECT_EQ(r->total_points, 16);
}

TEST(RenderSvg, TitlesLabelsAndNamesAreEscaped) {
  PlotSpec p = LinePlot(3);
  p.title = "a <b> & c";
  p.series[0].name = "x<y";
  p.x.label = "\"t\" (s)";
  p.labels.push_back({1.0, 0.0, "<peak>", "#000"});
  auto r = RenderSvg(p);
  ASSERT_TRUE(r.ok());
  EXPECT_THAT(r->svg, ::testing::HasSubstr("a &lt;b&gt; &amp; c"));
  EXPECT_THAT(r->svg, ::testing::HasSubstr("data-name=\"x&lt;y\""));
  EXPECT_THAT(r->svg, ::testing::HasSubstr("&quot;t&quot; (s)"));
  EXPECT_THAT(r->svg, ::testing::HasSubstr("&lt;peak&gt;"));
  EXPECT_THAT(r->svg, ::testing::Not(::testing::HasSubstr("<peak>")));
}

TEST(RenderSvg, EveryTickHasALabelInsideTheAxisRange) {
  auto r = RenderSvg(LinePlot(50));
  ASSERT_TRUE(r.ok());
  int x_labels = 0, y_labels = 0;
  for (auto at = r->svg.find("tick-label x"); at != std::string::npos;
       at = r->svg.find("tick-label x", at + 1)) {
    ++x_labels;
  }
  for (auto at = r->svg.find("tick-label y"); at != std::string::npos;
       at = r->svg.find("tick-label y", at + 1)) {
    ++y_labels;
  }
  EXPECT_EQ(x_labels, static_cast<int>(r->x_ticks.values.size()));
  EXPECT_EQ(y_labels, static_cast<int>(r->y_ticks.values.size()));
  EXPECT_GE(x_labels, 3);
  EXPECT_GE(y_labels, 3);
  EXPECT_LE(r->y_ticks.lo, -1.0 + 1e-3);  // sin over 0..4.9 reaches below -0.98
}

TEST(RenderSvg, EqualAspectGivesTheSameScaleOnBothAxes) {
  PlotSpec p;
  p.id = "eq";
  p.equal_aspect = true;
  Series s;
  s.name = "tri";
  s.x = {0.0, 0.44, 0.0};
  s.y = {0.0, -0.06, -0.65};
  p.series.push_back(s);
  auto r = RenderSvg(p);
  ASSERT_TRUE(r.ok());
  const double w = p.width_px - 78 - 18, h = p.height_px - 30 - 48;
  // Same px per metre on both axes (within rounding of the double arithmetic).
  constexpr double kScaleTolerance = 1e-9;
  EXPECT_NEAR(w / (r->x_ticks.hi - r->x_ticks.lo), h / (r->y_ticks.hi - r->y_ticks.lo),
              kScaleTolerance * w);
}

TEST(RenderSvg, RefusesBadSpecs) {
  PlotSpec p = LinePlot(3);
  p.id = "bad id";
  EXPECT_FALSE(RenderSvg(p).ok());
  p = LinePlot(3);
  p.series[0].y.pop_back();
  EXPECT_FALSE(RenderSvg(p).ok());
  p = LinePlot(3);
  p.x.scale = AxisScale::kLog10;
  p.x.min = 0.0;
  EXPECT_FALSE(RenderSvg(p).ok());
}

TEST(RenderHtmlReport, HasNoScriptAndRefusesDuplicateIds) {
  ReportDocument doc;
  doc.title = "T & <t>";
  ReportItem a;
  a.plot = LinePlot(5);
  a.caption = "caption <1>";
  ReportItem note;
  note.note = "a note";
  doc.items = {a, note};
  auto html = RenderHtmlReport(doc);
  ASSERT_TRUE(html.ok());
  EXPECT_THAT(html->html, ::testing::Not(::testing::HasSubstr("<script")));
  EXPECT_THAT(html->html, ::testing::Not(::testing::HasSubstr("http://www.example")));
  EXPECT_THAT(html->html, ::testing::HasSubstr("caption &lt;1&gt;"));
  ASSERT_EQ(html->plots.size(), 1u);
  EXPECT_EQ(html->plots[0].total_points, 5);
  EXPECT_THAT(html->notes, ::testing::ElementsAre("a note"));
  doc.items.push_back(a);
  EXPECT_FALSE(RenderHtmlReport(doc).ok());
}

}  // namespace
}  // namespace accelpos::report
