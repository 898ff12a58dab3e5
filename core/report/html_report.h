#pragma once
// The self-contained HTML page of `accelpos report`: inline SVG plots (core/report/svg_plot.h)
// with captions, notes and a results table; inline CSS, no script, no external resource, so
// the file opens offline in any browser and can be mailed or archived as it is.

#include <optional>
#include <string>
#include <vector>

#include "core/common/status.h"
#include "core/report/svg_plot.h"

namespace accelpos::report {

// One block of the page, in order: a heading, a paragraph, a plot with its caption, or a
// table (first row = header). Plots with `group` set to the same non-empty name are laid out
// side by side.
struct ReportItem {
  std::string heading;
  std::string note;
  std::optional<PlotSpec> plot;
  std::string caption;
  std::string group;
  std::vector<std::vector<std::string>> table;
};

struct ReportDocument {
  std::string title;
  std::vector<std::string> header_lines;  // source file, samples, calibration, ...
  std::vector<ReportItem> items;
};

struct PlotSummary {
  std::string id;
  std::string title;
  int total_points = 0;
  std::vector<std::string> series_names;
  std::vector<int> series_points;
};

struct HtmlReport {
  std::string html;
  std::vector<PlotSummary> plots;
  std::vector<std::string> notes;  // the document's paragraphs, in order
};

// InvalidArgument for a plot spec that does not validate (it names the plot) or for two
// plots with the same id.
Result<HtmlReport> RenderHtmlReport(const ReportDocument& document);

}  // namespace accelpos::report
