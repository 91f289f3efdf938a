"""The HTML reports as a browser lays them out: every page of each report/ folder given,
opened by headless Chromium and measured in the page itself (a wrapper page loads it in a
frame and reports what the layout engine computed), not only parsed as text as the Rust tests
do. Per page:

- it loads, has a title and at least one figure;
- every SVG figure is laid out at a readable size (at least 200 × 100 CSS px);
- every SVG draws: its lines, paths, markers and bars have non-empty bounding boxes (a plot
  whose series were all NaN, or whose viewBox missed them, has none);
- nothing is wider than the window (no figure or table forcing a horizontal scroll);
- every local link and image resolves to a file;
- a subject page leads with its verdict: the #verdict block is above every figure, and the
  first figure (a held-out trial's torques) comes before the calibration section.

    python3 check_report.py <root>/report [<root>/report ...]

Needs `chromium` (Debian's package) on PATH, or CHROMIUM=<binary>.
"""
import html
import json
import os
import pathlib
import re
import shutil
import subprocess
import sys
import tempfile
from urllib.parse import unquote, urlparse

WIDTH = 1280

WRAPPER = """<!doctype html><meta charset="utf-8"><body style="margin:0">
<iframe id="page" src="%s" style="width:%dpx;height:1000px;border:0"></iframe>
<pre id="result">not loaded</pre>
<script>
document.getElementById('page').addEventListener('load', () => {
  const d = document.getElementById('page').contentDocument;
  const out = {title: d.title, width: d.documentElement.scrollWidth, svgs: [], links: []};
  d.querySelectorAll('svg').forEach((s, i) => {
    const r = s.getBoundingClientRect();
    let marks = 0, empty = 0;
    s.querySelectorAll('path, polyline, line, rect, circle').forEach(p => {
      const b = p.getBBox();
      if (b.width > 0 || b.height > 0) { marks++; } else { empty++; }
    });
    const figure = s.closest('figure');
    out.svgs.push({index: i, figure: figure ? (figure.id || '') : '', width: r.width,
                   height: r.height, marks: marks, empty: empty});
  });
  const verdict = d.getElementById('verdict');
  out.verdictTop = verdict ? verdict.getBoundingClientRect().top : null;
  const firstFigure = d.querySelector('figure');
  out.firstFigureTop = firstFigure ? firstFigure.getBoundingClientRect().top : null;
  out.firstFigureId = firstFigure ? (firstFigure.id || '') : '';
  const calibration = Array.from(d.querySelectorAll('h2')).find(h => h.textContent.startsWith('Calibration'));
  out.calibrationTop = calibration ? calibration.getBoundingClientRect().top : null;
  d.querySelectorAll('a[href], img[src]').forEach(a => {
    out.links.push(a.getAttribute('href') || a.getAttribute('src'));
  });
  document.getElementById('result').textContent = JSON.stringify(out);
});
</script>"""


def chromium():
    binary = os.environ.get("CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
    if not binary:
        sys.exit("check_report.py: no chromium on PATH (apt-get install chromium), or set CHROMIUM")
    return binary


def measure(binary, page, scratch):
    wrapper = scratch / "wrapper.html"
    wrapper.write_text(WRAPPER % (page.resolve().as_uri(), WIDTH), encoding="utf-8")
    dom = subprocess.run(
        [binary, "--headless", "--no-sandbox", "--disable-gpu", "--allow-file-access-from-files",
         f"--user-data-dir={scratch / 'profile'}", "--virtual-time-budget=20000",
         f"--window-size={WIDTH + 40},1200", "--dump-dom", wrapper.as_uri()],
        capture_output=True, text=True, timeout=120, check=True).stdout
    found = re.search(r'<pre id="result">(.*?)</pre>', dom, re.S)
    if not found or found.group(1) == "not loaded":
        raise AssertionError(f"{page}: the page did not load in the browser")
    return json.loads(html.unescape(found.group(1)))


def check(page, m):
    problems = []
    if not m["title"]:
        problems.append("no <title>")
    if not m["svgs"]:
        problems.append("no SVG figure")
    for s in m["svgs"]:
        where = f"SVG {s['index']}" + (f" (figure #{s['figure']})" if s["figure"] else "")
        if s["width"] < 200 or s["height"] < 100:
            problems.append(f"{where} laid out at {s['width']:.0f} × {s['height']:.0f} px")
        if s["marks"] < 3:
            problems.append(f"{where} draws {s['marks']} visible marks ({s['empty']} empty)")
    if m.get("calibrationTop") is not None:
        # A subject page: the answer first.
        if m.get("verdictTop") is None:
            problems.append("a subject page without its verdict block")
        elif m["firstFigureTop"] is not None and m["verdictTop"] > m["firstFigureTop"]:
            problems.append("the verdict is below the first figure")
        if not m["firstFigureId"].startswith("trial-") or m["firstFigureTop"] > m["calibrationTop"]:
            problems.append("the first figure is not a held-out trial's, above the calibration")
    if m["width"] > WIDTH + 1:
        problems.append(f"the page is {m['width']} px wide in a {WIDTH} px window")
    for link in m["links"]:
        url = urlparse(link)
        if url.scheme or link.startswith("#"):
            continue
        target = (page.parent / unquote(url.path)).resolve()
        if not target.exists():
            problems.append(f"link {link!r} points to a missing file")
    return problems


def main(folders):
    binary = chromium()
    version = subprocess.run([binary, "--version"], capture_output=True, text=True).stdout.strip()
    print(f"browser: {version}")
    failures = 0
    pages = 0
    with tempfile.TemporaryDirectory() as scratch:
        scratch = pathlib.Path(scratch)
        for folder in map(pathlib.Path, folders):
            for page in sorted(folder.glob("*.html")):
                m = measure(binary, page, scratch)
                problems = check(page, m)
                pages += 1
                marks = sum(s["marks"] for s in m["svgs"])
                status = "ok" if not problems else "FAILED"
                print(f"{status}: {page} ({len(m['svgs'])} figures, {marks} marks, {m['width']} px wide)")
                for p in problems:
                    print(f"  {p}")
                failures += bool(problems)
    if pages == 0:
        sys.exit("check_report.py: no HTML pages found")
    if failures:
        sys.exit(f"{failures} of {pages} report pages failed in the browser")
    print(f"all {pages} report pages laid out and drawn in the browser")


if __name__ == "__main__":
    main(sys.argv[1:])
