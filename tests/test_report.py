"""The run report opens offline in a real headless browser, with every figure and part."""
import os
import re
import shutil
import subprocess

import pytest

from pipeline import examples



def _chromium():
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        msg = "chromium is not installed (make test installs it with apt-get where it can)"
        if os.environ.get("SMCOG_REQUIRE_BROWSER"):
            pytest.fail(msg)
        pytest.skip(msg)
    return path


def test_report_is_self_contained(plates_run):
    page = (plates_run / "report.html").read_text()
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:|//|file:)""", page), "no external resource"
    for name in examples.SHAPES:
        assert page.count(name) >= 4         # parts table, design, Fig. 6, Fig. 7
    assert "rotary DoF needed" in page and "(Fig. 6)" in page and "(Fig. 7)" in page
    assert (plates_run / "figures" / "clamps.json").exists()


def test_report_in_headless_chromium(plates_run, tmp_path):
    browser = _chromium()
    url = (plates_run / "report.html").resolve().as_uri()
    proc = subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", "--virtual-time-budget=5000",
                           f"--user-data-dir={tmp_path / 'profile'}", "--enable-logging=stderr", "--v=0",
                           "--dump-dom", url], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    body = re.search(r"<body([^>]*)>", proc.stdout)
    assert body, proc.stdout[:500]
    attrs = dict(re.findall(r'data-(\w+)="([^"]*)"', body.group(1)))
    # 3 boundary bands, 3 distributions, one grasp on 3 parts
    assert int(attrs["images"]) == 9 and attrs["loaded"] == attrs["images"], attrs
    assert attrs["errors"] == "0"
    assert not re.search(r"CONSOLE.*(Error|Uncaught)", proc.stderr)
    for name in examples.SHAPES:
        assert name in proc.stdout
