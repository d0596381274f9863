"""The HTML report in a real headless browser (Debian's chromium + chromedriver, via Selenium).

Not skipped when the browser is missing: it fails and says what to install
(``make test`` installs both packages).
"""
import shutil
from pathlib import Path

import numpy as np
import pytest

from _evaluation_fakes import G1, FakeDataset, bop_row, models
from taskpose.evaluation.benchmark import evaluate
from taskpose.evaluation.report import write_report
from taskpose.se3 import phi

CHROMIUM = ("/usr/bin/chromium", "chromium", "chromium-browser")
CHROMEDRIVER = ("/usr/bin/chromedriver", "chromedriver")


def _find(names):
    for n in names:
        p = n if Path(n).is_file() else shutil.which(n)
        if p:
            return p
    return None


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("report")
    ds = FakeDataset(n_images=9)
    rng = np.random.default_rng(4)
    paths = []
    for name, scale in (("GC <i>&amp;</i>", 0.5), ("x'\"><img src=y onerror=alert(1)>", 3.0)):
        lines = ["scene_id,im_id,obj_id,score,R,t,time"]
        for t in ds.targets():
            for g in (g for g in ds.gt(1, t.im_id) if g.obj_id == t.obj_id):
                th = rng.normal(size=6) * scale * np.r_[0.003, 0.002, 0.002, 0.04, 0.03, 0.05]
                lines.append(bop_row(1, t.im_id, t.obj_id, 0.5, g.T_sensor_model @ G1 @ phi(th) @ np.linalg.inv(G1)))
        lines.append("1,0,1,0.2,<b>bad</b>,1 2 3,0")
        p = tmp / f"m{len(paths)}.csv"
        p.write_text("\n".join(lines) + "\n")
        paths.append((name, p))
    out = tmp / "eval"
    doc = evaluate(ds, paths, out, models=models(), n_boot=100, progress=False)
    html = write_report(out, tmp / "report.html", title="report <test>")
    return html, doc


def test_report_renders_in_headless_chromium(report):
    html_path, doc = report
    chromium, driver = _find(CHROMIUM), _find(CHROMEDRIVER)
    if chromium is None or driver is None:
        pytest.fail("the browser test needs Debian's chromium and chromium-driver: "
                    "apt-get install -y chromium chromium-driver (make test installs them)")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common.by import By

    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for arg in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                "--disable-dev-shm-usage", f"--user-data-dir={html_path.parent / 'chrome-profile'}"):
        opts.add_argument(arg)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    browser = webdriver.Chrome(service=Service(driver), options=opts)
    try:
        browser.set_page_load_timeout(60)
        browser.get(html_path.resolve().as_uri())
        assert browser.title == "report <test>"
        errors = [e for e in browser.get_log("browser") if e.get("level") == "SEVERE"]
        assert errors == [], errors
        # no input string became markup: no injected element, no script ran
        assert browser.find_elements(By.CSS_SELECTOR, "img[src='y']") == []
        assert browser.find_elements(By.TAG_NAME, "script") == []
        assert browser.find_elements(By.TAG_NAME, "i") == []
        table = browser.find_element(By.CSS_SELECTOR, "#paper-table table")
        assert table.is_displayed() and table.size["width"] > 0
        text = table.text
        assert "GC <i>&amp;</i>" in text and "onerror=alert(1)>" in text
        imgs = browser.find_elements(By.CSS_SELECTOR, "figure img")
        n_png = sum(str(f).endswith(".png") for f in doc["figures"])
        assert n_png >= 4 and len(imgs) == n_png
        for img in imgs:
            browser.execute_script("arguments[0].scrollIntoView();", img)
            assert browser.execute_script("return arguments[0].complete && arguments[0].naturalWidth", img) > 0
            assert img.is_displayed()
    finally:
        browser.quit()
