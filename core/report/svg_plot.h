#pragma once
// A small SVG plot writer for the HTML report (`accelpos report`): linear and log10 axes
// with "nice" tick labels, line / points / band / error-bar / marker series, a legend and
// text labels. Pure string output (fmt only), so it lives in core: it is a file-format
// writer like core/io, reusable by any tool, and testable without a browser.
//
// Output contract (the report test in a browser relies on it):
// - the root is <svg class="plot" id=ID data-series=K>;
// - every drawn series is ONE element with class "series <kind>" and data-points = the
//   number of data points drawn (non-finite values, and values ≤ 0 on a log axis, are
//   skipped and split a line into pieces): kLine a <path> with one "M"/"L" command per
//   point; kBand a closed <path> with 2 vertices per point; kErrorBars and kMarkers a <path>
//   with one "M … L …" segment per point; kPoints a <g> with one <circle> per point;
// - tick labels are <text class="tick-label x|y">, axis titles <text class="axis-label">.
// Coordinates are written with one decimal (0.1 px), enough for a screen.

#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/common/status.h"

namespace accelpos::report {

enum class AxisScale { kLinear, kLog10 };

struct AxisSpec {
  std::string label;  // title with its unit, e.g. "tau (s)"
  AxisScale scale = AxisScale::kLinear;
  std::optional<double> min, max;  // unset: the data's range (linear: rounded out to ticks)
  bool include_zero = false;       // linear: the range contains 0
};

struct Ticks {
  double lo = 0.0, hi = 1.0;  // the axis range (data units)
  double step = 0.0;          // linear: the tick step; log: the step in decades (1)
  std::vector<double> values;
  std::vector<std::string> labels;
  std::vector<double> minor;  // log: 2…9 × 10^k inside the range (no labels)
};

// Linear ticks of step 1, 2 or 5 × 10^k giving about `target` intervals over [lo, hi]
// (after Heckbert, "Nice numbers for graph labels", Graphics Gems, 1990). extend: the range is
// rounded out to multiples of the step; otherwise only the ticks inside [lo, hi] are kept.
// lo == hi is widened to a unit interval around the value.
Ticks NiceLinearTicks(double lo, double hi, int target = 5, bool extend = true);
// Log10 ticks over [lo, hi] (both > 0), rounded out to whole decades: every decade labelled
// "10^k" (as text "1e-3" style when span < 2 decades: then 2× and 5× are labelled as well).
// Wide ranges label every n-th decade so that at most ~8 labels show.
Ticks LogTicks(double lo, double hi);
// The label of a linear tick at `value` with spacing `step` (as many decimals as the step).
std::string FormatLinearTick(double value, double step);
// &, <, >, " and ' replaced by entities (text content and attribute values).
std::string EscapeXml(std::string_view s);

enum class SeriesKind {
  kLine,       // polyline through (x, y)
  kPoints,     // a dot at each (x, y)
  kBand,       // filled area between y_lo and y_hi over x
  kErrorBars,  // vertical segment y_lo..y_hi at each x
  kMarkers,    // vertical line across the plot at each x (y unused)
};
const char* SeriesKindName(SeriesKind kind);

struct Series {
  std::string name;  // legend entry; empty: not in the legend
  SeriesKind kind = SeriesKind::kLine;
  std::vector<double> x, y;
  std::vector<double> y_lo, y_hi;  // kBand, kErrorBars: same length as x
  std::string color = "#1f77b4";   // CSS colour (escaped)
  bool dashed = false;
  double width = 1.5;  // stroke width, or the dot radius of kPoints (px)
  double opacity = 1.0;
};

struct TextLabel {
  double x = 0.0, y = 0.0;  // data units
  std::string text;
  std::string color = "#222";
};

struct PlotSpec {
  std::string id;  // element id: letters, digits, '-' and '_'
  std::string title;
  AxisSpec x, y;
  std::vector<Series> series;
  std::vector<TextLabel> labels;
  bool equal_aspect = false;  // one data unit is as long on both axes (linear only)
  int width_px = 760;
  int height_px = 360;
  Status Validate() const;
};

struct RenderedPlot {
  std::string svg;
  std::vector<int> series_points;  // per series of the spec, the points drawn
  int total_points = 0;
  Ticks x_ticks, y_ticks;
};

// InvalidArgument for a bad spec (id, sizes, mismatched lengths, a log axis with a
// non-positive fixed bound). A plot without any drawable point is still drawn (axes over
// a unit range) with total_points == 0: the caller decides whether that is an error.
Result<RenderedPlot> RenderSvg(const PlotSpec& spec);

}  // namespace accelpos::report
