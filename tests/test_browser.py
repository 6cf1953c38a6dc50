"""The HTML report in a real browser: Debian's chromium, headless, driven by Playwright.

The log's base F/T topic, its frame id, the joint topic and the log's file name are markup. The
page must show them as text and hold no script or event handler; it must fetch nothing beyond
itself and its data: figures, log no console error, raise no page error, open no dialog, and show
every section of the template and every figure. Skips when chromium or playwright is absent.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest
from typer.testing import CliRunner

from ftaudit import ingest, model
from ftaudit import simulate as sim
from ftaudit.cli import app
from ftaudit.records import LogFormat

from .conftest import noisy_config

if TYPE_CHECKING:
    from playwright.sync_api import BrowserContext, ConsoleMessage, Dialog, Page, Route

CHROMIUM = shutil.which("chromium")
if CHROMIUM is None:
    pytest.skip(
        "Debian's chromium is not installed (apt-get install chromium)", allow_module_level=True
    )
sync_api = pytest.importorskip(
    "playwright.sync_api", reason="the playwright package is not installed"
)

CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
REPO = Path(__file__).resolve().parents[1]

BASE_TOPIC = "<script>alert(1)</script>"
BASE_FRAME = '"><img src=x onerror=alert(2)>'
JOINT_TOPIC = "'><svg onload=alert(3)>"
LOG_NAME = '"><img src=x onerror=alert(4)>.mcap'  # a file name cannot hold "/"
HOSTILE = (BASE_TOPIC, BASE_FRAME, JOINT_TOPIC, LOG_NAME)

runner = CliRunner()


def template_sections() -> list[str]:
    """The ids of the report template's <h2> sections, in page order."""
    text = (resources.files("ftaudit") / "templates" / "report.html.j2").read_text("utf-8")
    return re.findall(r'<h2 id="([^"]+)"', text)


def artifact_dir() -> Path:
    """Where test artefacts go: $FTAUDIT_ARTIFACTS, else reports/test-artifacts (git-ignored)."""
    folder = Path(os.environ.get("FTAUDIT_ARTIFACTS") or REPO / "reports" / "test-artifacts")
    folder.mkdir(parents=True, exist_ok=True)
    return folder


@dataclass
class Watch:
    """Everything a page did that a self-contained, script-free report must not do."""

    requests: list[str] = field(default_factory=list)
    blocked: list[str] = field(default_factory=list)
    console_errors: list[str] = field(default_factory=list)
    page_errors: list[str] = field(default_factory=list)
    dialogs: list[str] = field(default_factory=list)

    def route(self, route: Route) -> None:
        """Let file: and data: through; record and abort anything else before it leaves."""
        if route.request.url.startswith(("file:", "data:")):
            route.continue_()
        else:
            self.blocked.append(route.request.url)
            route.abort()

    def console(self, message: ConsoleMessage) -> None:
        if message.type == "error":
            self.console_errors.append(message.text)

    def dialog(self, dialog: Dialog) -> None:
        self.dialogs.append(f"{dialog.type}: {dialog.message}")
        dialog.dismiss()


@pytest.fixture(scope="module")
def hostile_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A 6 s noisy simulation whose file name, topic names and frame id are markup, and the
    cell file that names its topics. The arm carries a 1.5 kg payload its URDF does not know,
    so that identify --payload has one to find (it writes none when there is none; on 3 s the
    unknown load leaves no contact-free sample to judge it on)."""
    folder = tmp_path_factory.mktemp("browser")
    load = model.Payload(mass=1.5, com=np.array([0.01, -0.02, 0.05]), inertia=np.eye(3) * 3e-3)
    cfg = replace(noisy_config(duration_s=6.0), payload=load)
    res = sim.simulate(cfg)
    assert res.base is not None
    log = folder / LOG_NAME
    ingest.write_log(
        log,
        LogFormat.ROS2_MCAP,  # a bare .mcap: MCAP channels take any topic string
        joints=[replace(res.joints, topic=JOINT_TOPIC)],
        wrenches=[replace(res.base, topic=BASE_TOPIC, frame_id=BASE_FRAME)],
        robot_description=res.robot_description,
    )
    cell = folder / "cell.toml"
    cell.write_text(
        '[robot]\nname = "lwa4d"\n'
        f"[sensors.base]\ntopic = {json.dumps(BASE_TOPIC)}\n"
        f"[sensors.joints]\ntopic = {json.dumps(JOINT_TOPIC)}\n"
    )
    return log, cell


@pytest.fixture(scope="module")
def report(hostile_log: tuple[Path, Path]) -> Path:
    """report.html of the hostile log."""
    log, cell = hostile_log
    out = log.parent / "out"
    r = runner.invoke(app, ["analyze", str(log), "-c", str(cell), "-o", str(out), "-q"])
    assert r.exit_code == 0, r.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["sensors"]["base"]["topic"] == BASE_TOPIC
    assert summary["sensors"]["joints"]["topic"] == JOINT_TOPIC
    return out / "report.html"


@pytest.fixture(scope="module")
def identify_report(hostile_log: tuple[Path, Path]) -> Path:
    """The report.html of 'ftaudit identify --payload' on the hostile log."""
    log, cell = hostile_log
    out = log.parent / "identify"
    r = runner.invoke(app, ["identify", str(log), "--payload", "-c", str(cell), "-o", str(out),
                            "-q"])  # fmt: skip
    assert r.exit_code == 0, r.output
    return out / "report.html"


@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory) -> Iterator[BrowserContext]:
    """A persistent chromium context on a fresh profile; ``visit`` routes its requests."""
    with sync_api.sync_playwright() as p:
        context = p.chromium.launch_persistent_context(
            user_data_dir=tmp_path_factory.mktemp("chromium-profile"),
            executable_path=CHROMIUM,
            headless=True,
            args=CHROMIUM_ARGS,
        )
        context.set_default_timeout(15_000)
        yield context
        context.close()


def visit(context: BrowserContext, url: str) -> tuple[Page, Watch]:
    """Open ``url`` in a new page of ``context``, watched from its first request."""
    watch = Watch()
    context.unroute("**/*")
    context.route("**/*", watch.route)
    page = context.new_page()
    page.on("request", lambda request: watch.requests.append(request.url))
    page.on("console", watch.console)
    page.on("pageerror", lambda error: watch.page_errors.append(str(error)))
    page.on("dialog", watch.dialog)
    page.goto(url, wait_until="load")
    return page, watch


def test_the_watch_sees_what_it_guards_against(browser: BrowserContext, tmp_path: Path) -> None:
    """Control: a page that does every forbidden thing is caught on every count."""
    bad = tmp_path / "bad.html"
    bad.write_text(
        '<!DOCTYPE html><html><body><img src="https://example.invalid/x.png">'
        '<script>console.error("boom"); alert("hi"); throw new Error("thrown");</script>'
        "</body></html>"
    )
    page, watch = visit(browser, bad.as_uri())
    page.close()
    assert watch.blocked == ["https://example.invalid/x.png"]
    assert "https://example.invalid/x.png" in watch.requests
    assert "boom" in watch.console_errors
    assert watch.dialogs == ["alert: hi"]
    assert any("thrown" in e for e in watch.page_errors)


def test_report_in_headless_chromium(browser: BrowserContext, report: Path) -> None:
    url = report.as_uri()
    pages_before = len(browser.pages)
    page, watch = visit(browser, url)

    assert [u for u in watch.requests if not u.startswith("data:")] == [url]
    assert watch.blocked == []
    assert watch.console_errors == []
    assert watch.page_errors == []
    assert watch.dialogs == []

    sections = template_sections()
    assert sections[0] == "summary" and sections[-1] == "reproduction"
    assert page.eval_on_selector_all("h2[id]", "els => els.map(e => e.id)") == sections
    for sid in sections:
        assert page.locator(f"h2#{sid}").is_visible(), sid

    text = page.inner_text("body")
    for hostile in HOSTILE:
        assert hostile in text, hostile
    assert page.eval_on_selector_all("script, svg, iframe, object, embed", "els => els.length") == 0
    handlers = page.eval_on_selector_all(
        "*",
        "els => els.flatMap(e => Array.from(e.attributes)"
        ".filter(a => a.name.startsWith('on')).map(a => e.tagName + ' ' + a.name))",
    )
    assert handlers == []

    images = page.eval_on_selector_all(
        "img", "els => els.map(e => [e.alt, e.src.slice(0, 26), e.complete, e.naturalWidth])"
    )
    assert len(images) >= 8  # motion, model fit x2, external effect x2, bias x2, detection, ...
    for alt, src, complete, width in images:
        assert src == "data:image/svg+xml;base64,", alt
        assert complete and width > 0, alt
    assert any(alt.endswith(": where the contact was") for alt, *_ in images)

    shot = artifact_dir() / "report-browser.png"
    page.screenshot(path=str(shot), full_page=True)
    print(f"screenshot: {shot}")
    assert shot.stat().st_size > 0
    page.close()
    assert len(browser.pages) == pages_before  # no popup or extra window stayed open
    assert watch.dialogs == [] and watch.page_errors == [] and watch.console_errors == []


def test_identify_report_in_headless_chromium(
    browser: BrowserContext, identify_report: Path
) -> None:
    """identify's report: self-contained, script-free, the log's markup name shown as text,
    every section and both figures (held-out RMS bars, held-out residuals) rendered; the arm's
    identified payload mass is what it shows."""
    url = identify_report.as_uri()
    page, watch = visit(browser, url)
    assert [u for u in watch.requests if not u.startswith("data:")] == [url]
    assert watch.blocked == watch.console_errors == watch.page_errors == watch.dialogs == []
    text = (resources.files("ftaudit") / "templates" / "identify.html.j2").read_text("utf-8")
    sections = re.findall(r'<h2 id="([^"]+)"', text)
    assert page.eval_on_selector_all("h2[id]", "els => els.map(e => e.id)") == sections
    body = page.inner_text("body")
    assert LOG_NAME in body
    # the simulated arm carries 1.5 kg its URDF does not know: the report shows the mass that
    # identify.json holds (on this short, noisy log with contacts, not the truth)
    found = json.loads((identify_report.parent / "identify.json").read_text("utf-8"))
    assert f"{found['mass_kg']:.4g} kg" in body
    assert page.eval_on_selector_all("script, svg, iframe, object, embed", "els => els.length") == 0
    images = page.eval_on_selector_all(
        "img", "els => els.map(e => [e.alt, e.src.slice(0, 26), e.complete, e.naturalWidth])"
    )
    assert len(images) == 2
    for alt, src, complete, width in images:
        assert src == "data:image/svg+xml;base64," and complete and width > 0, alt
    rows = page.eval_on_selector_all("#fit + p + table tr", "els => els.length")
    assert rows == 1 + 13  # header + 7 joints + 6 base channels
    shot = artifact_dir() / "identify-browser.png"
    page.screenshot(path=str(shot), full_page=True)
    page.close()
