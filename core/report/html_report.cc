#include "core/report/html_report.h"

#include <set>

#include <fmt/format.h>

namespace accelpos::report {
namespace {

constexpr const char* kStyle = R"~(
body { font-family: sans-serif; margin: 24px; color: #222; max-width: 1600px; }
h1 { font-size: 22px; } h2 { font-size: 17px; margin-top: 28px; border-bottom: 1px solid #ccc; }
.header p { margin: 2px 0; color: #444; }
figure { margin: 12px 0; display: inline-block; vertical-align: top; }
figcaption { font-size: 12px; color: #444; max-width: 760px; margin-top: 4px; }
.group { display: flex; flex-wrap: wrap; gap: 8px; }
.group figcaption { max-width: 380px; }
p.note { background: #fff8e0; border-left: 4px solid #e0b000; padding: 6px 10px; }
table { border-collapse: collapse; font-size: 13px; }
td, th { border: 1px solid #ccc; padding: 3px 8px; text-align: right; }
th { background: #f0f0f0; }
)~";

}  // namespace

Result<HtmlReport> RenderHtmlReport(const ReportDocument& document) {
  HtmlReport out;
  std::string& html = out.html;
  html += "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n";
  html += fmt::format("<title>{}</title>\n<style>{}</style>\n</head>\n<body>\n",
                      EscapeXml(document.title), kStyle);
  html += fmt::format("<h1>{}</h1>\n<div class=\"header\">\n", EscapeXml(document.title));
  for (const std::string& line : document.header_lines) {
    html += fmt::format("<p>{}</p>\n", EscapeXml(line));
  }
  html += "</div>\n";
  std::set<std::string> ids;
  std::string open_group;
  auto close_group = [&] {
    if (!open_group.empty()) html += "</div>\n";
    open_group.clear();
  };
  for (const ReportItem& item : document.items) {
    if (item.group != open_group) {
      close_group();
      if (!item.group.empty()) {
        html += fmt::format("<div class=\"group\" id=\"group-{}\">\n", EscapeXml(item.group));
        open_group = item.group;
      }
    }
    if (!item.heading.empty()) {
      close_group();
      html += fmt::format("<h2>{}</h2>\n", EscapeXml(item.heading));
    }
    if (!item.note.empty()) {
      html += fmt::format("<p class=\"note\">{}</p>\n", EscapeXml(item.note));
      out.notes.push_back(item.note);
    }
    if (!item.table.empty()) {
      html += "<table>\n";
      for (std::size_t r = 0; r < item.table.size(); ++r) {
        html += "<tr>";
        for (const std::string& cell : item.table[r]) {
          html += r == 0 ? "<th>" + EscapeXml(cell) + "</th>" : "<td>" + EscapeXml(cell) + "</td>";
        }
        html += "</tr>\n";
      }
      html += "</table>\n";
    }
    if (item.plot) {
      if (!ids.insert(item.plot->id).second) {
        return InvalidArgument(fmt::format("report: two plots with id '{}'", item.plot->id));
      }
      auto rendered = RenderSvg(*item.plot);
      if (!rendered.ok()) return rendered.status();
      html += fmt::format("<figure id=\"figure-{}\">\n{}\n<figcaption>{}</figcaption>\n</figure>\n",
                          item.plot->id, rendered->svg, EscapeXml(item.caption));
      PlotSummary summary;
      summary.id = item.plot->id;
      summary.title = item.plot->title;
      summary.total_points = rendered->total_points;
      for (std::size_t i = 0; i < item.plot->series.size(); ++i) {
        summary.series_names.push_back(item.plot->series[i].name);
        summary.series_points.push_back(rendered->series_points[i]);
      }
      out.plots.push_back(std::move(summary));
    }
  }
  close_group();
  html += "</body>\n</html>\n";
  return out;
}

}  // namespace accelpos::report
