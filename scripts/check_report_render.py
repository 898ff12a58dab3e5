#!/usr/bin/python3
"""Checks that an `accelpos report` HTML file is really drawn by a browser (headless Chromium).

  scripts/check_report_render.py REPORT.html SUMMARY.json WORKDIR

SUMMARY.json is the `accelpos report --json` line (plots and the points of each series).
A copy of the report with a small probe script appended (the report itself has no script) is
loaded twice in headless Chromium at the same window width: once with --dump-dom, where the
probe has written, for every <svg class="plot">, its layout box, its plot area, the tick
labels with their rendered size, and every series element with its data-points attribute,
the number of points in its geometry (path commands, circles) and its rendered bounding box;
once with --screenshot, whose pixels are read with PIL. Each plot of the summary must:
  - exist in the DOM with the same number of series, each with the summary's point count,
    that count equal to the points in the element's geometry, and at least one point;
  - have at least 2 tick labels on each axis, every label non-empty with a non-zero box;
  - have "ink" (pixels darker than the grid lines or coloured) on at least MIN_INK of its
    plot area in the screenshot, so an empty or broken plot fails.
Prints one JSON line with the per-plot findings; exit 0 all good, 1 a check failed, 77 when
chromium or PIL is not installed (the caller skips), 2 usage.
Runs with Debian's /usr/bin/python3 and python3-pil (scripts/setup --profile test).
"""
import html
import json
import os
import re
import shutil
import subprocess
import sys

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                  "--disable-background-networking", "--hide-scrollbars"]
WINDOW_WIDTH = 1280
# Fraction of a plot area that must carry ink. A plot with one short line still inks ~0.2 %
# (a 1.5 px line across 680 px of a 680 x 280 px area); the grid and frame are excluded by
# the colour test, so an empty plot inks ~0 %.
MIN_INK = 0.001
# A pixel is ink when darker than the grid (#e4e4e4 = 228) or clearly coloured.
INK_DARKNESS = 200
INK_SATURATION = 40
# Pixels inset from the plot-area frame (the frame itself is dark).
FRAME_INSET = 3

PROBE = r"""
<script>
(function () {
  function count(el) {
    if (el.tagName.toLowerCase() === 'g') return el.querySelectorAll('circle').length;
    var d = el.getAttribute('d') || '';
    var cls = el.getAttribute('class') || '';
    var cmds = (d.match(/[ML]/g) || []).length;
    if (cls.indexOf('band') >= 0) return cmds / 2;
    if (cls.indexOf('error-bars') >= 0 || cls.indexOf('markers') >= 0) return cmds / 2;
    return cmds;
  }
  var out = [];
  document.querySelectorAll('svg.plot').forEach(function (svg) {
    var r = svg.getBoundingClientRect();
    var area = svg.querySelector('rect.plot-area').getBoundingClientRect();
    var ticks = {x: [], y: []};
    svg.querySelectorAll('text.tick-label').forEach(function (t) {
      var b = t.getBBox();
      ticks[t.classList.contains('x') ? 'x' : 'y'].push([t.textContent, b.width, b.height]);
    });
    var series = [];
    svg.querySelectorAll('.series').forEach(function (s) {
      var b = s.getBBox();
      series.push({name: s.getAttribute('data-name'), cls: s.getAttribute('class'),
                   data_points: parseInt(s.getAttribute('data-points'), 10),
                   geometry_points: count(s), bbox: [b.width, b.height]});
    });
    out.push({id: svg.id, rect: [r.x + window.scrollX, r.y + window.scrollY, r.width, r.height],
              area: [area.x + window.scrollX, area.y + window.scrollY, area.width, area.height],
              ticks: ticks, series: series});
  });
  document.body.setAttribute('data-probe', JSON.stringify(
      {plots: out, height: document.documentElement.scrollHeight}));
})();
</script>
"""


def chromium(args, timeout=180):
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    return subprocess.run([exe] + CHROMIUM_FLAGS + args, capture_output=True, text=True,
                          timeout=timeout)


def main():
    if len(sys.argv) != 4:
        print(__doc__, file=sys.stderr)
        return 2
    report, summary_path, workdir = sys.argv[1:]
    if not (shutil.which("chromium") or shutil.which("chromium-browser")):
        print("SKIP: chromium is not installed (scripts/setup --profile test installs it)")
        return 77
    try:
        from PIL import Image
    except ImportError:
        print("SKIP: python3-pil is not installed (scripts/setup --profile test installs it)")
        return 77
    with open(summary_path) as f:
        summary = json.load(f)
    with open(report) as f:
        page = f.read()
    if "<script" in page:
        print(json.dumps({"ok": False, "error": "the report itself contains a script"}))
        return 1
    probe_path = os.path.join(workdir, "probe.html")
    with open(probe_path, "w") as f:
        f.write(page.replace("</body>", PROBE + "</body>"))
    url = "file://" + os.path.abspath(probe_path)

    dom = chromium(["--window-size=%d,1000" % WINDOW_WIDTH, "--dump-dom", url])
    m = re.search(r'data-probe="([^"]*)"', dom.stdout)
    if dom.returncode != 0 or not m:
        print(json.dumps({"ok": False, "error": "chromium --dump-dom gave no probe",
                          "returncode": dom.returncode, "stderr": dom.stderr[-2000:]}))
        return 1
    probe = json.loads(html.unescape(m.group(1)))
    height = int(probe["height"]) + 20
    shot_path = os.path.join(workdir, "report.png")
    shot = chromium(["--window-size=%d,%d" % (WINDOW_WIDTH, height), "--screenshot=" + shot_path,
                     url])
    if shot.returncode != 0 or not os.path.exists(shot_path):
        print(json.dumps({"ok": False, "error": "chromium --screenshot failed",
                          "stderr": shot.stderr[-2000:]}))
        return 1
    image = Image.open(shot_path).convert("RGB")

    by_id = {p["id"]: p for p in probe["plots"]}
    failures = []
    findings = []
    for plot in summary["plots"]:
        pid = plot["id"]
        p = by_id.get(pid)
        if p is None:
            failures.append("%s: not in the rendered DOM" % pid)
            continue
        found = {"id": pid, "series": []}
        if len(p["series"]) != len(plot["series"]):
            failures.append("%s: %d series rendered, summary has %d" %
                            (pid, len(p["series"]), len(plot["series"])))
        for want, got in zip(plot["series"], p["series"]):
            found["series"].append([got["name"], got["data_points"], got["geometry_points"]])
            if got["data_points"] != want["points"] or got["geometry_points"] != want["points"]:
                failures.append("%s/%s: summary %d points, data-points %d, geometry %s" %
                                (pid, want["name"], want["points"], got["data_points"],
                                 got["geometry_points"]))
            if want["points"] < 1:
                failures.append("%s/%s: no point drawn" % (pid, want["name"]))
        for axis in ("x", "y"):
            labels = p["ticks"][axis]
            found["ticks_" + axis] = [t[0] for t in labels]
            if len(labels) < 2:
                failures.append("%s: %d tick labels on %s" % (pid, len(labels), axis))
            for text, w, h in labels:
                if not text.strip() or w <= 0 or h <= 0:
                    failures.append("%s: empty or unrendered %s tick label '%s'" % (pid, axis, text))
        x, y, w, h = [int(round(v)) for v in p["area"]]
        box = (x + FRAME_INSET, y + FRAME_INSET, x + w - FRAME_INSET, y + h - FRAME_INSET)
        if box[2] > image.width or box[3] > image.height or box[2] <= box[0]:
            failures.append("%s: plot area %s outside the %dx%d screenshot" %
                            (pid, box, image.width, image.height))
            continue
        ink = 0
        pixels = list(image.crop(box).getdata())
        for r, g, b in pixels:
            if min(r, g, b) < INK_DARKNESS or max(r, g, b) - min(r, g, b) > INK_SATURATION:
                ink += 1
        found["ink"] = ink / max(1, len(pixels))
        if found["ink"] < MIN_INK:
            failures.append("%s: blank (ink %.5f of the plot area < %g)" % (pid, found["ink"], MIN_INK))
        findings.append(found)
    print(json.dumps({"ok": not failures, "failures": failures, "plots": findings,
                      "screenshot": [image.width, image.height]}))
    return 0 if not failures else 1


if __name__ == "__main__":
    sys.exit(main())
