"""``results/index.html`` of a real ``wacrobot run``: opened in headless Chromium where it is
installed (every image decoded by the browser, the summary table rendered); checked with an HTML
parser and Pillow in any case. Without Chromium the test says so (a warning in the summary).
"""
from __future__ import annotations

import json
import re
import shutil
import subprocess
import warnings
from html.parser import HTMLParser

import pytest

TINY = ('tracked_arm = {arm}\nstop_time = 0.6\n[{traj}]\nstart = 0.0\nend = 0.05\n'
        'duration = 0.4\nblend = 0.1\n')
SCENARIOS = {"tiny-wheels": dict(arm=1, traj="wheel"), "tiny-arm": dict(arm=2, traj="arm")}
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


@pytest.fixture(scope="module")
def results(fmu_dir, tmp_path_factory):
    """A two-scenario run with figures and animations, written by the CLI."""
    from scenarios.cli import main

    folder = tmp_path_factory.mktemp("page")
    files = []
    for name, keys in SCENARIOS.items():
        path = folder / f"{name}.toml"
        path.write_text(TINY.format(**keys))
        files.append(str(path))
    out = folder / "results"
    assert main(["run", *files, "--out", str(out), "--fmu-dir", str(fmu_dir), "--quiet",
                 "--jobs", "1"]) == 0   # one worker process: the default path, cheaper
    return out


class _Page(HTMLParser):
    """Collects images, links, the summary table's cells and any external reference."""

    def __init__(self):
        super().__init__()
        self.images, self.links, self.external = [], [], []
        self.tables, self._cell, self._row, self._table = [], None, None, None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for key in ("src", "href"):
            if re.match(r"^[a-z]+://|^//", a.get(key) or ""):
                self.external.append(a[key])
        if tag == "img":
            self.images.append(a.get("src"))
        elif tag == "a" and not (a.get("href") or "#").startswith("#"):
            self.links.append(a["href"])
        elif tag == "table":
            self._table = {"class": a.get("class"), "rows": []}
        elif tag == "tr" and self._table is not None:
            self._row = []
        elif tag in ("td", "th") and self._row is not None:
            self._cell = ""

    def handle_data(self, data):
        if self._cell is not None:
            self._cell += data

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row.append(self._cell.strip())
            self._cell = None
        elif tag == "tr" and self._row is not None:
            self._table["rows"].append(self._row)
            self._row = None
        elif tag == "table" and self._table is not None:
            self.tables.append(self._table)
            self._table = None


def _parse(path):
    page = _Page()
    page.feed(path.read_text(encoding="utf-8"))
    return page


def test_page_links_every_file_and_shows_the_table(results):
    from PIL import Image

    index = results / "index.html"
    page = _parse(index)
    assert page.external == []                  # no network, no CDN
    expected = {f"{n}/{f}" for n in SCENARIOS for f in (
        "animation.gif", "snapshots.png", "responses.png", "tracking_errors.png",
        "trajectories.png")}
    assert set(page.images) == expected
    for src in page.images:
        with Image.open(results / src) as image:
            image.verify()                      # a complete, decodable image file
    for name in SCENARIOS:
        for f in ("result.csv", "metrics.json", "run.log"):
            assert f"{name}/{f}" in page.links
    assert all((results / href).is_file() for href in page.links)
    summary = next(t for t in page.tables if t["class"] == "summary")
    head, *rows = summary["rows"]
    assert head == [c.strip() for c in
                    (results / "summary.md").read_text().splitlines()[0].strip("|").split("|")]
    assert [r[0] for r in rows] == list(SCENARIOS)
    x_err = head.index("max x err [m]")
    for row, name in zip(rows, SCENARIOS):
        saved = json.loads((results / name / "metrics.json").read_text())
        assert float(row[x_err]) == pytest.approx(saved["tracking_error"]["x"]["max"], rel=1e-3)
    settings = next(t for t in page.tables if t["class"] == "settings")
    labels = {r[0]: r[1] for r in settings["rows"]}
    assert labels["coupling"] == "gauss-seidel" and labels["communication step [s]"] == "0.001"


_CHECK_SCRIPT = """<script>
window.addEventListener("load", function () {
  var imgs = Array.prototype.map.call(document.images, function (i) {
    return {src: i.getAttribute("src"), ok: i.complete && i.naturalWidth > 0,
            w: i.naturalWidth, h: i.naturalHeight};
  });
  var t = document.querySelector("table.summary");
  var out = {images: imgs, rows: t ? t.tBodies[0].rows.length : -1,
             tableHeight: t ? t.getBoundingClientRect().height : 0};
  var pre = document.createElement("pre");
  pre.id = "page-check";
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>"""


def test_page_renders_in_headless_chromium(results):
    browser = next((shutil.which(n) for n in CHROMIUM_NAMES if shutil.which(n)), None)
    if browser is None:
        warnings.warn("Chromium is not installed: results/index.html was checked with an HTML "
                      "parser and Pillow only (test_page_links_every_file_and_shows_the_table)",
                      stacklevel=2)
        return
    # The page itself has no script; a copy beside it adds one that reports what loaded.
    page = (results / "index.html").read_text(encoding="utf-8")
    probe = results / "_page_check.html"
    probe.write_text(page.replace("</body>", _CHECK_SCRIPT + "</body>"), encoding="utf-8")
    try:
        done = subprocess.run(
            [browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
             "--no-first-run", "--allow-file-access-from-files", "--virtual-time-budget=20000",
             "--dump-dom", probe.as_uri()],
            capture_output=True, text=True, timeout=120)
    finally:
        probe.unlink()
    match = re.search(r'<pre id="page-check">(.*?)</pre>', done.stdout, re.S)
    assert match, f"no page report from {browser}: {done.stderr[-800:]}"
    report = json.loads(match.group(1).replace("&quot;", '"').replace("&amp;", "&"))
    assert len(report["images"]) == 5 * len(SCENARIOS)
    bad = [i["src"] for i in report["images"] if not i["ok"]]
    assert bad == [], f"images Chromium could not load: {bad}"
    assert all(i["w"] >= 300 and i["h"] >= 200 for i in report["images"])
    assert report["rows"] == len(SCENARIOS) and report["tableHeight"] > 20
