#include "core/report/svg_plot.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <fmt/format.h>

namespace accelpos::report {
namespace {

// Plot-area margins (px): room for the y tick labels, the title and the x axis labels.
constexpr int kMarginLeft = 78;
constexpr int kMarginRight = 18;
constexpr int kMarginTop = 30;
constexpr int kMarginBottom = 48;
// Relative slack when comparing a tick to the range ends (floating multiples of the step).
constexpr double kTickSlack = 1e-9;

// Heckbert's nice number: 1, 2, 5 or 10 × 10^k near x.
double NiceNumber(double x, bool round) {
  const double e = std::floor(std::log10(x));
  const double f = x / std::pow(10.0, e);
  double nf;
  if (round) {
    nf = f < 1.5 ? 1.0 : f < 3.0 ? 2.0 : f < 7.0 ? 5.0 : 10.0;
  } else {
    nf = f <= 1.0 ? 1.0 : f <= 2.0 ? 2.0 : f <= 5.0 ? 5.0 : 10.0;
  }
  return nf * std::pow(10.0, e);
}

bool IdChar(char c) {
  return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '-' ||
         c == '_';
}

struct Range {
  double lo = std::numeric_limits<double>::infinity();
  double hi = -std::numeric_limits<double>::infinity();
  void Add(double v, AxisScale scale) {
    if (!std::isfinite(v) || (scale == AxisScale::kLog10 && v <= 0.0)) return;
    lo = std::min(lo, v);
    hi = std::max(hi, v);
  }
  bool empty() const { return !(lo <= hi); }
};

Ticks AxisTicks(const AxisSpec& axis, Range data, bool extend_allowed) {
  if (axis.scale == AxisScale::kLog10) {
    if (data.empty()) data = {1.0, 10.0};
    const double lo = axis.min.value_or(data.lo);
    const double hi = axis.max.value_or(data.hi);
    Ticks t = LogTicks(lo, std::max(hi, lo));
    if (axis.min || axis.max) {
      t.lo = lo;
      t.hi = hi > lo ? hi : lo * 10.0;
      auto outside = [&](double v) {
        return v < t.lo * (1 - kTickSlack) || v > t.hi * (1 + kTickSlack);
      };
      std::vector<double> values;
      std::vector<std::string> labels;
      for (std::size_t i = 0; i < t.values.size(); ++i) {
        if (outside(t.values[i])) continue;
        values.push_back(t.values[i]);
        labels.push_back(t.labels[i]);
      }
      t.values = std::move(values);
      t.labels = std::move(labels);
      std::erase_if(t.minor, outside);
    }
    return t;
  }
  if (axis.include_zero) {
    data.Add(0.0, AxisScale::kLinear);
  }
  if (data.empty()) data = {0.0, 1.0};
  const double lo = axis.min.value_or(data.lo);
  const double hi = axis.max.value_or(data.hi);
  const bool fixed = axis.min.has_value() || axis.max.has_value();
  return NiceLinearTicks(lo, hi, 5, extend_allowed && !fixed);
}

class Transform {
 public:
  Transform(const Ticks& t, AxisScale scale, double px0, double px1)
      : log_(scale == AxisScale::kLog10), px0_(px0), px1_(px1) {
    a_ = T(t.lo);
    b_ = T(t.hi);
    if (!(b_ > a_)) b_ = a_ + 1.0;
  }
  double operator()(double v) const { return px0_ + (T(v) - a_) / (b_ - a_) * (px1_ - px0_); }
  bool Valid(double v) const { return std::isfinite(v) && (!log_ || v > 0.0); }

 private:
  double T(double v) const { return log_ ? std::log10(v) : v; }
  bool log_;
  double px0_, px1_, a_ = 0.0, b_ = 1.0;
};

std::string Px(double v) { return fmt::format("{:.1f}", v); }

std::string StrokeAttrs(const Series& s) {
  std::string a =
      fmt::format(R"~( fill="none" stroke="{}" stroke-width="{:g}")~", EscapeXml(s.color), s.width);
  if (s.dashed) a += R"~( stroke-dasharray="6 4")~";
  if (s.opacity < 1.0) a += fmt::format(R"~( stroke-opacity="{:g}")~", s.opacity);
  return a;
}

// A tick label; log decades "10^k" become 10 with a raised exponent.
std::string TickLabelText(const std::string& label) {
  if (label.rfind("10^", 0) == 0) {
    return fmt::format(R"~(10<tspan dy="-6" font-size="9">{}</tspan>)~",
                       EscapeXml(label.substr(3)));
  }
  return EscapeXml(label);
}

}  // namespace

Ticks NiceLinearTicks(double lo, double hi, int target, bool extend) {
  if (lo > hi) std::swap(lo, hi);
  if (!(hi > lo)) {
    const double half = lo == 0.0 ? 0.5 : 0.5 * std::abs(lo);
    lo -= half;
    hi += half;
  }
  target = std::max(target, 2);
  // Heckbert rounds the range to a nice number first; dividing the raw range keeps closer
  // to `target` intervals (114 over 5 → 20, not 50 with only 3 intervals).
  const double step = NiceNumber((hi - lo) / target, true);
  Ticks t;
  t.step = step;
  const double first = extend ? std::floor(lo / step) : std::ceil(lo / step - kTickSlack);
  const double last = extend ? std::ceil(hi / step) : std::floor(hi / step + kTickSlack);
  t.lo = extend ? first * step : lo;
  t.hi = extend ? last * step : hi;
  for (double k = first; k <= last; k += 1.0) {
    double v = k * step;
    if (std::abs(v) < step * kTickSlack) v = 0.0;  // no "-0"
    t.values.push_back(v);
    t.labels.push_back(FormatLinearTick(v, step));
  }
  return t;
}

Ticks LogTicks(double lo, double hi) {
  if (!(lo > 0.0) || !std::isfinite(lo)) lo = 1.0;
  if (!(hi > lo) || !std::isfinite(hi)) hi = lo * 10.0;
  int klo = static_cast<int>(std::floor(std::log10(lo) + kTickSlack));
  int khi = static_cast<int>(std::ceil(std::log10(hi) - kTickSlack));
  if (khi <= klo) khi = klo + 1;
  Ticks t;
  t.lo = std::pow(10.0, klo);
  t.hi = std::pow(10.0, khi);
  t.step = 1.0;
  const int span = khi - klo;
  if (span < 2) {
    for (int k = klo; k <= khi; ++k) {
      for (double m : {1.0, 2.0, 5.0}) {
        const double v = m * std::pow(10.0, k);
        if (v > t.hi * (1 + kTickSlack)) break;
        t.values.push_back(v);
        t.labels.push_back(fmt::format("{:g}", v));
      }
      for (double m : {3.0, 4.0, 6.0, 7.0, 8.0, 9.0}) {
        if (k < khi) t.minor.push_back(m * std::pow(10.0, k));
      }
    }
    return t;
  }
  const int every = (span + 7) / 8;  // at most ~8 labelled decades
  for (int k = klo; k <= khi; ++k) {
    const double decade = std::pow(10.0, k);
    if ((k - klo) % every == 0) {
      t.values.push_back(decade);
      t.labels.push_back(fmt::format("10^{}", k));
    } else {
      t.minor.push_back(decade);
    }
    if (every == 1 && k < khi) {
      for (int m = 2; m <= 9; ++m) t.minor.push_back(m * decade);
    }
  }
  return t;
}

std::string FormatLinearTick(double value, double step) {
  if (!(step > 0.0) || !std::isfinite(step)) return fmt::format("{:g}", value);
  const double max_abs = std::max(std::abs(value), step);
  if (step < 1e-4 || max_abs >= 1e6) return fmt::format("{:.3g}", value);
  const int decimals = std::max(0, static_cast<int>(std::ceil(-std::log10(step) - kTickSlack)));
  return fmt::format("{:.{}f}", value, decimals);
}

std::string EscapeXml(std::string_view s) {
  std::string out;
  out.reserve(s.size());
  for (char c : s) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      case '\'':
        out += "&#39;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

const char* SeriesKindName(SeriesKind kind) {
  switch (kind) {
    case SeriesKind::kLine:
      return "line";
    case SeriesKind::kPoints:
      return "points";
    case SeriesKind::kBand:
      return "band";
    case SeriesKind::kErrorBars:
      return "error-bars";
    case SeriesKind::kMarkers:
      return "markers";
  }
  return "?";
}

Status PlotSpec::Validate() const {
  if (id.empty() || !std::all_of(id.begin(), id.end(), IdChar)) {
    return InvalidArgument(fmt::format("plot id '{}': use letters, digits, '-', '_'", id));
  }
  if (width_px < 200 || height_px < 120) {
    return InvalidArgument(
        fmt::format("plot '{}': size {}x{} px is below 200x120", id, width_px, height_px));
  }
  for (const AxisSpec* a : {&x, &y}) {
    const char* which = a == &x ? "x" : "y";
    if (a->scale == AxisScale::kLog10 &&
        ((a->min && !(*a->min > 0.0)) || (a->max && !(*a->max > 0.0)))) {
      return InvalidArgument(
          fmt::format("plot '{}': log {} axis needs positive bounds", id, which));
    }
    if (a->min && a->max && !(*a->max > *a->min)) {
      return InvalidArgument(fmt::format("plot '{}': {} axis max <= min", id, which));
    }
  }
  if (equal_aspect && (x.scale != AxisScale::kLinear || y.scale != AxisScale::kLinear)) {
    return InvalidArgument(fmt::format("plot '{}': equal_aspect needs linear axes", id));
  }
  for (std::size_t i = 0; i < series.size(); ++i) {
    const Series& s = series[i];
    const bool needs_y = s.kind == SeriesKind::kLine || s.kind == SeriesKind::kPoints;
    const bool needs_bounds = s.kind == SeriesKind::kBand || s.kind == SeriesKind::kErrorBars;
    if ((needs_y && s.y.size() != s.x.size()) ||
        (needs_bounds && (s.y_lo.size() != s.x.size() || s.y_hi.size() != s.x.size()))) {
      return InvalidArgument(
          fmt::format("plot '{}': series {} ('{}'): lengths of x and y differ", id, i, s.name));
    }
  }
  return Status::Ok();
}

Result<RenderedPlot> RenderSvg(const PlotSpec& spec) {
  ACCELPOS_RETURN_IF_ERROR(spec.Validate());
  // The data range over drawable points only (a point without a position on one axis does
  // not stretch the other).
  auto valid = [](double v, AxisScale scale) {
    return std::isfinite(v) && (scale == AxisScale::kLinear || v > 0.0);
  };
  Range xr, yr;
  for (const Series& s : spec.series) {
    for (std::size_t i = 0; i < s.x.size(); ++i) {
      if (!valid(s.x[i], spec.x.scale)) continue;
      if (s.kind == SeriesKind::kMarkers) {
        xr.Add(s.x[i], spec.x.scale);
        continue;
      }
      const bool bounds = s.kind == SeriesKind::kBand || s.kind == SeriesKind::kErrorBars;
      const double a = bounds ? s.y_lo[i] : s.y[i];
      const double b = bounds ? s.y_hi[i] : s.y[i];
      if (!valid(a, spec.y.scale) || !valid(b, spec.y.scale)) continue;
      xr.Add(s.x[i], spec.x.scale);
      yr.Add(a, spec.y.scale);
      yr.Add(b, spec.y.scale);
    }
  }
  for (const TextLabel& l : spec.labels) {
    xr.Add(l.x, spec.x.scale);
    yr.Add(l.y, spec.y.scale);
  }
  const double left = kMarginLeft, top = kMarginTop;
  const double w = spec.width_px - kMarginLeft - kMarginRight;
  const double h = spec.height_px - kMarginTop - kMarginBottom;
  Ticks xt = AxisTicks(spec.x, xr, true);
  Ticks yt = AxisTicks(spec.y, yr, true);
  if (spec.equal_aspect) {
    // Widen the axis with more px per unit around its centre, then label inside the range.
    const double sx = w / (xt.hi - xt.lo), sy = h / (yt.hi - yt.lo);
    const double s = std::min(sx, sy);
    const double xc = 0.5 * (xt.lo + xt.hi), yc = 0.5 * (yt.lo + yt.hi);
    xt = NiceLinearTicks(xc - 0.5 * w / s, xc + 0.5 * w / s, 6, false);
    yt = NiceLinearTicks(yc - 0.5 * h / s, yc + 0.5 * h / s, 5, false);
  }
  const Transform tx(xt, spec.x.scale, left, left + w);
  const Transform ty(yt, spec.y.scale, top + h, top);

  RenderedPlot out;
  std::string& svg = out.svg;
  svg += fmt::format(
      R"~(<svg xmlns="http://www.w3.org/2000/svg" class="plot" id="{0}" width="{1}" height="{2}" )~"
      R"~(viewBox="0 0 {1} {2}" data-series="{3}" font-family="sans-serif" font-size="11">)~",
      spec.id, spec.width_px, spec.height_px, spec.series.size());
  svg += '\n';
  svg += fmt::format(R"~(<title>{}</title>)~", EscapeXml(spec.title));
  svg +=
      fmt::format(R"~(<rect width="{}" height="{}" fill="#fff"/>)~", spec.width_px, spec.height_px);
  svg += fmt::format(R"~(<defs><clipPath id="{}-clip"><rect x="{}" y="{}" width="{}" )~"
                     R"~(height="{}"/></clipPath></defs>)~",
                     spec.id, Px(left), Px(top), Px(w), Px(h));
  svg += '\n';
  // Grid, ticks and labels.
  svg += R"~(<g class="axis x">)~";
  for (double v : xt.minor) {
    svg += fmt::format(R"~(<line x1="{0}" x2="{0}" y1="{1}" y2="{2}" stroke="#999"/>)~", Px(tx(v)),
                       Px(top + h), Px(top + h + 3));
  }
  for (std::size_t i = 0; i < xt.values.size(); ++i) {
    const std::string px = Px(tx(xt.values[i]));
    svg += fmt::format(R"~(<line x1="{0}" x2="{0}" y1="{1}" y2="{2}" stroke="#e4e4e4"/>)~", px,
                       Px(top), Px(top + h));
    svg += fmt::format(R"~(<line x1="{0}" x2="{0}" y1="{1}" y2="{2}" stroke="#444"/>)~", px,
                       Px(top + h), Px(top + h + 5));
    svg +=
        fmt::format(R"~(<text class="tick-label x" x="{}" y="{}" text-anchor="middle">{}</text>)~",
                    px, Px(top + h + 18), TickLabelText(xt.labels[i]));
  }
  svg += fmt::format(R"~(<text class="axis-label x" x="{}" y="{}" text-anchor="middle">{}</text>)~",
                     Px(left + 0.5 * w), Px(spec.height_px - 8.0), EscapeXml(spec.x.label));
  svg += "</g>\n<g class=\"axis y\">";
  for (double v : yt.minor) {
    svg += fmt::format(R"~(<line x1="{0}" x2="{1}" y1="{2}" y2="{2}" stroke="#999"/>)~",
                       Px(left - 3), Px(left), Px(ty(v)));
  }
  for (std::size_t i = 0; i < yt.values.size(); ++i) {
    const std::string py = Px(ty(yt.values[i]));
    svg += fmt::format(R"~(<line x1="{0}" x2="{1}" y1="{2}" y2="{2}" stroke="#e4e4e4"/>)~",
                       Px(left), Px(left + w), py);
    svg += fmt::format(R"~(<line x1="{0}" x2="{1}" y1="{2}" y2="{2}" stroke="#444"/>)~",
                       Px(left - 5), Px(left), py);
    svg += fmt::format(
        R"~(<text class="tick-label y" x="{}" y="{}" text-anchor="end" dy="0.32em">{}</text>)~",
        Px(left - 8), py, TickLabelText(yt.labels[i]));
  }
  svg += fmt::format(R"~(<text class="axis-label y" transform="translate(14 {}) rotate(-90)" )~"
                     R"~(text-anchor="middle">{}</text>)~",
                     Px(top + 0.5 * h), EscapeXml(spec.y.label));
  svg += "</g>\n";
  svg += fmt::format(
      R"~(<rect class="plot-area" x="{}" y="{}" width="{}" height="{}" fill="none" stroke="#444"/>)~",
      Px(left), Px(top), Px(w), Px(h));
  svg += fmt::format(R"~(<text class="plot-title" x="{}" y="18" font-size="13" )~"
                     R"~(font-weight="bold">{}</text>)~",
                     Px(left), EscapeXml(spec.title));
  svg += '\n';

  // Series, clipped to the plot area.
  svg += fmt::format(R"~(<g clip-path="url(#{}-clip)">)~", spec.id);
  svg += '\n';
  for (const Series& s : spec.series) {
    int n = 0;
    std::string body;
    const std::size_t count = s.x.size();
    switch (s.kind) {
      case SeriesKind::kLine: {
        bool pen_down = false;
        for (std::size_t i = 0; i < count; ++i) {
          if (!tx.Valid(s.x[i]) || !ty.Valid(s.y[i])) {
            pen_down = false;
            continue;
          }
          body += fmt::format("{}{} {} ", pen_down ? 'L' : 'M', Px(tx(s.x[i])), Px(ty(s.y[i])));
          pen_down = true;
          ++n;
        }
        svg +=
            fmt::format(R"~(<path class="series line" data-name="{}" data-points="{}" d="{}"{}/>)~",
                        EscapeXml(s.name), n, body, StrokeAttrs(s));
        break;
      }
      case SeriesKind::kPoints: {
        for (std::size_t i = 0; i < count; ++i) {
          if (!tx.Valid(s.x[i]) || !ty.Valid(s.y[i])) continue;
          body += fmt::format(R"~(<circle cx="{}" cy="{}" r="{:g}"/>)~", Px(tx(s.x[i])),
                              Px(ty(s.y[i])), s.width);
          ++n;
        }
        svg += fmt::format(
            R"~(<g class="series points" data-name="{}" data-points="{}" fill="{}"{}>{}</g>)~",
            EscapeXml(s.name), n, EscapeXml(s.color),
            s.opacity < 1.0 ? fmt::format(R"~( fill-opacity="{:g}")~", s.opacity) : "", body);
        break;
      }
      case SeriesKind::kBand: {
        std::vector<std::size_t> ok;
        for (std::size_t i = 0; i < count; ++i) {
          if (tx.Valid(s.x[i]) && ty.Valid(s.y_lo[i]) && ty.Valid(s.y_hi[i])) ok.push_back(i);
        }
        for (std::size_t j = 0; j < ok.size(); ++j) {
          body += fmt::format("{}{} {} ", j == 0 ? 'M' : 'L', Px(tx(s.x[ok[j]])),
                              Px(ty(s.y_hi[ok[j]])));
        }
        for (std::size_t j = ok.size(); j-- > 0;) {
          body += fmt::format("L{} {} ", Px(tx(s.x[ok[j]])), Px(ty(s.y_lo[ok[j]])));
        }
        if (!ok.empty()) body += 'Z';
        n = static_cast<int>(ok.size());
        svg += fmt::format(
            R"~(<path class="series band" data-name="{}" data-points="{}" d="{}" fill="{}" )~"
            R"~(fill-opacity="{:g}" stroke="none"/>)~",
            EscapeXml(s.name), n, body, EscapeXml(s.color), std::min(s.opacity, 0.25));
        break;
      }
      case SeriesKind::kErrorBars: {
        for (std::size_t i = 0; i < count; ++i) {
          if (!tx.Valid(s.x[i]) || !ty.Valid(s.y_lo[i]) || !ty.Valid(s.y_hi[i])) continue;
          const std::string px = Px(tx(s.x[i]));
          body += fmt::format("M{0} {1} L{0} {2} ", px, Px(ty(s.y_lo[i])), Px(ty(s.y_hi[i])));
          ++n;
        }
        svg += fmt::format(
            R"~(<path class="series error-bars" data-name="{}" data-points="{}" d="{}"{}/>)~",
            EscapeXml(s.name), n, body, StrokeAttrs(s));
        break;
      }
      case SeriesKind::kMarkers: {
        for (std::size_t i = 0; i < count; ++i) {
          if (!tx.Valid(s.x[i])) continue;
          const std::string px = Px(tx(s.x[i]));
          body += fmt::format("M{0} {1} L{0} {2} ", px, Px(top), Px(top + h));
          ++n;
        }
        svg += fmt::format(
            R"~(<path class="series markers" data-name="{}" data-points="{}" d="{}"{}/>)~",
            EscapeXml(s.name), n, body, StrokeAttrs(s));
        break;
      }
    }
    svg += '\n';
    out.series_points.push_back(n);
    out.total_points += n;
  }
  for (const TextLabel& l : spec.labels) {
    if (!tx.Valid(l.x) || !ty.Valid(l.y)) continue;
    svg += fmt::format(R"~(<text class="label" x="{}" y="{}" fill="{}">{}</text>)~",
                       Px(tx(l.x) + 5), Px(ty(l.y) - 5), EscapeXml(l.color), EscapeXml(l.text));
  }
  svg += "</g>\n";

  // Legend, top right inside the plot area.
  std::vector<const Series*> named;
  for (const Series& s : spec.series) {
    if (!s.name.empty()) named.push_back(&s);
  }
  if (!named.empty()) {
    std::size_t longest = 0;
    for (const Series* s : named) longest = std::max(longest, s->name.size());
    // ~6 px per character of the 11 px sans-serif font, plus the swatch.
    const double lw = 34.0 + 6.0 * static_cast<double>(longest);
    const double lh = 8.0 + 16.0 * static_cast<double>(named.size());
    const double lx = left + w - lw - 6, ly = top + 6;
    svg +=
        fmt::format(R"~(<g class="legend"><rect x="{}" y="{}" width="{}" height="{}" fill="#fff" )~"
                    R"~(fill-opacity="0.85" stroke="#bbb"/>)~",
                    Px(lx), Px(ly), Px(lw), Px(lh));
    for (std::size_t i = 0; i < named.size(); ++i) {
      const Series& s = *named[i];
      const double yy = ly + 12.0 + 16.0 * static_cast<double>(i);
      const std::string color = EscapeXml(s.color);
      if (s.kind == SeriesKind::kBand) {
        svg += fmt::format(R"~(<rect x="{}" y="{}" width="18" height="8" fill="{}" )~"
                           R"~(fill-opacity="0.3"/>)~",
                           Px(lx + 6), Px(yy - 4), color);
      } else if (s.kind == SeriesKind::kPoints) {
        svg += fmt::format(R"~(<circle cx="{}" cy="{}" r="3" fill="{}"/>)~", Px(lx + 15), Px(yy),
                           color);
      } else {
        svg += fmt::format(R"~(<line x1="{0}" x2="{1}" y1="{2}" y2="{2}"{3}/>)~", Px(lx + 6),
                           Px(lx + 24), Px(yy), StrokeAttrs(s));
      }
      svg += fmt::format(R"~(<text class="legend-label" x="{}" y="{}" dy="0.32em">{}</text>)~",
                         Px(lx + 30), Px(yy), EscapeXml(s.name));
    }
    svg += "</g>\n";
  }
  svg += "</svg>";
  out.x_ticks = std::move(xt);
  out.y_ticks = std::move(yt);
  return out;
}

}  // namespace accelpos::report
