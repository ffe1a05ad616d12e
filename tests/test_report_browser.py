"""The report in a real browser: headless Chromium (Debian's ``chromium``) opens
report.html and every image decodes, every internal link has its target, nothing is
fetched but the page itself and the console shows no error. The same checker run on
a damaged copy finds each kind of damage (it can fail)."""

from __future__ import annotations

from pathlib import Path

import pytest
from _browser import find_chromium, inspect_page
from test_report_common import add_tuning, build_store

pytestmark = pytest.mark.skipif(
    find_chromium() is None,
    reason="chromium not installed (apt-get install chromium; .ci/run installs it)",
)


@pytest.fixture(scope="module")
def report_html(tmp_path_factory) -> Path:
    from fddflight.report.html import build_report

    root = build_store(tmp_path_factory.mktemp("browser") / "r")
    add_tuning(root)
    return build_report(root).html


def test_report_opens_clean_in_chromium(report_html):
    report, url = inspect_page(report_html)
    assert report.images >= 5 and report.bad_images == []
    assert report.links >= 8 and report.dangling_links == []
    assert report.fetched_elsewhere(url) == []
    assert report.requests[:1] == [url]
    assert report.console_errors == []


def test_the_checker_finds_broken_images_links_fetches_and_errors(report_html, tmp_path):
    text = report_html.read_text()
    first = text.index('src="data:image/png;base64,') + len('src="data:image/png;base64,')
    text = text[:first] + "AAAAnotapng" + text[first + 40 :]
    extra = (
        '<a href="#nowhere">x</a><img alt="net" src="http://127.0.0.1:9/x.png">'
        '<script>console.error("boom")</script>'
    )
    bad = tmp_path / "bad.html"
    bad.write_text(text.replace("</body>", extra + "</body>"))
    report, url = inspect_page(bad)
    assert len(report.bad_images) == 2  # the damaged PNG and the one from the network
    assert report.dangling_links == ["#nowhere"]
    assert report.fetched_elsewhere(url) == ["http://127.0.0.1:9/x.png"]
    assert any("boom" in e for e in report.console_errors)
