"""The HTML report: one self-contained file (inline CSS, figures as embedded SVG), every string
from a log or a config escaped by jinja2's autoescaping; its paged PDF (xhtml2pdf, the figures
drawn as vectors by svglib), the identification report, and the one jinja environment the fleet
page shares."""

from __future__ import annotations

import functools
import hashlib
import io
import json
import logging
import shutil
import subprocess
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from jinja2 import Environment, FileSystemBytecodeCache, PackageLoader, select_autoescape

from ftaudit.atomic import atomic_write, write_text
from ftaudit.contact.arrows import ARROW_M_PER_N, ARROW_MAX_M
from ftaudit.errors import ReportError
from ftaudit.report.decimate import PLOT_POINTS
from ftaudit.report.studies import fit_check_figure, heldout_figure
from ftaudit.text import shown

if TYPE_CHECKING:
    from ftaudit.identify import ChannelCheck, HeldOut


LAYOUT_TITLES = {"joints": "Joint torque sensors", "base": "Base F/T sensor"}


def write_identify_report(
    path: Path,
    info: dict[str, Any],
    checks: tuple[ChannelCheck, ...],
    held: HeldOut | None,
    offsets: dict[str, np.ndarray],
) -> None:
    """Write the identification's report.html (identify.json's content ``info``, the held-out
    figures of the estimate's checks and residuals; ``offsets`` gives the layouts' channels)."""
    figures = {}
    if checks:
        figures["fit"] = fit_check_figure(checks)
    if held is not None:
        groups = [(LAYOUT_TITLES[name], len(v)) for name, v in offsets.items()]
        figures["heldout"] = heldout_figure(held, groups, [c.channel for c in checks])
    html = environment().get_template("identify.html.j2").render(s=info, fig=figures)
    write_text(path, html)


def _pretty_json(x: Any) -> str:
    """JSON for a <pre> block: literal characters (autoescaping makes them safe), not jinja's
    tojson \u003c escapes, so a topic reads as its name."""
    return json.dumps(x, indent=2, ensure_ascii=False)


def _compiled_templates() -> FileSystemBytecodeCache | None:
    """jinja's cache of compiled templates in its own private folder of the temporary folder
    (compiling the report's template takes 0.2 s of each process); the files are named for
    this module's source, which sets the environment's options (jinja checks each template's
    source itself), so that an environment made otherwise never reads them. None where jinja
    cannot make that folder safely."""
    own = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:16]
    try:
        return FileSystemBytecodeCache(pattern=f"ftaudit-{own}-%s.cache")
    except (OSError, RuntimeError):
        return None


@functools.lru_cache(maxsize=1)
def environment() -> Environment:
    """The jinja environment of ftaudit's pages (the report, the identification report and the
    fleet page): the package's templates, autoescaped, with the ``pretty_json`` filter; one per
    process, so that each template is compiled once (a fleet batch's worker renders many),
    and its compiled code kept on disk between processes (:func:`_compiled_templates`)."""
    env = Environment(
        loader=PackageLoader("ftaudit", "templates"),
        autoescape=select_autoescape(["html", "j2"], default=True),
        trim_blocks=True,
        lstrip_blocks=True,
        finalize=shown,
        bytecode_cache=_compiled_templates(),
    )
    env.filters["pretty_json"] = _pretty_json
    return env


OTHER_TOPICS_LISTED = 50  # topics the analysis does not read, listed in the data overview


@dataclass(frozen=True)
class TopicOverview:
    """The data overview's topics, (name, summary entry) pairs: every topic the analysis reads
    (the sensors' streams, the robot descriptions), then the first ``OTHER_TOPICS_LISTED`` of
    the others in name order; ``others_total`` and ``others_messages`` count all the others."""

    used: list[tuple[str, dict[str, Any]]]
    others: list[tuple[str, dict[str, Any]]]
    others_total: int
    others_messages: int


def topic_overview(summary: dict[str, Any]) -> TopicOverview:
    """The topics the report lists (summary.json keeps them all): a log with thousands of
    topics it does not read gets a table of a few dozen rows, not thousands."""
    topics: dict[str, dict[str, Any]] = summary["log"]["topics"]
    sensors = summary.get("sensors", {})
    read = {sensors.get(k, {}).get("topic") for k in ("joints", "base")}
    read |= {st.get("topic") for st in summary.get("alignment", {}).get("streams", [])}
    used = {n for n in topics if n in read or n.endswith("robot_description")}
    rest = sorted(n for n in topics if n not in used)
    return TopicOverview(
        [(n, topics[n]) for n in sorted(used)],
        [(n, topics[n]) for n in rest[:OTHER_TOPICS_LISTED]],
        len(rest),
        sum(int(topics[n].get("count") or 0) for n in rest),
    )


def _page(summary: dict[str, Any], figures: dict[str, str], **extra: Any) -> str:
    return (
        environment()
        .get_template("report.html.j2")
        .render(
            s=summary,
            fig=figures,
            plot_points=PLOT_POINTS,
            arrow_m_per_n=ARROW_M_PER_N,
            arrow_max_m=ARROW_MAX_M,
            topics=topic_overview(summary),
            **extra,
        )
    )


def render_html(summary: dict[str, Any], figures: dict[str, str]) -> str:
    """The report page from the summary and the embedded figures."""
    return _page(summary, figures)


def write_report(path: Path, summary: dict[str, Any], figures: dict[str, str]) -> None:
    """Write report.html atomically."""
    html = render_html(summary, figures)
    atomic_write(path, lambda p: write_text(p, html))


_FONTS = {
    # (weight, style) -> DejaVu file (covers Greek and maths symbols)
    ("normal", "normal"): "DejaVuSans.ttf",
    ("bold", "normal"): "DejaVuSans-Bold.ttf",
    ("normal", "italic"): "DejaVuSans-Oblique.ttf",
    ("bold", "italic"): "DejaVuSans-BoldOblique.ttf",
}


FONT_DIRS = (  # where systems install DejaVu (Debian and Ubuntu first)
    "/usr/share/fonts/truetype/dejavu",
    "/usr/share/fonts/dejavu",
    "/usr/share/fonts/TTF",
    "/usr/share/fonts/dejavu-sans-fonts",
    "/usr/local/share/fonts",
    "/Library/Fonts",
)


@functools.cache
def font_dir() -> Path | None:
    """The folder of the DejaVu fonts the PDF embeds: a usual system folder, or where
    fontconfig finds DejaVu Sans; None when neither has it (the PDF then uses its built-in
    Helvetica, without Greek)."""
    for d in FONT_DIRS:
        if (Path(d) / _FONTS["normal", "normal"]).is_file():
            return Path(d)
    if shutil.which("fc-match"):
        try:
            found = subprocess.run(["fc-match", "-f", "%{file}", "DejaVu Sans"],
                                   capture_output=True, text=True, timeout=10).stdout  # fmt: skip
        except (OSError, subprocess.SubprocessError):
            return None
        if Path(found).name == _FONTS["normal", "normal"] and Path(found).is_file():
            return Path(found).parent
    return None


def _pdf_css() -> str:
    """Paged-media style for the PDF: A4, DejaVu fonts (when the system has them), figures at
    the text width."""
    fonts = font_dir()
    faces = "".join(
        f'@font-face {{ font-family: "DejaVu"; src: url("{(fonts / name).as_posix()}"); '
        f"font-weight: {weight}; font-style: {style}; }}\n"
        for (weight, style), name in _FONTS.items()
        if fonts is not None and (fonts / name).is_file()
    )
    mono = fonts / "DejaVuSansMono.ttf" if fonts is not None else None
    if mono is not None and mono.is_file():
        faces += (
            f'@font-face {{ font-family: "DejaVuMono"; src: url("{mono.as_posix()}"); '
            "font-weight: normal; font-style: normal; }\n"
        )
    return (
        faces + "@page { size: a4 portrait; margin: 1.6cm 1.4cm 1.8cm 1.4cm;"
        " @frame footer { -pdf-frame-content: pdf-footer; bottom: 0.6cm; margin-left: 1.4cm;"
        " margin-right: 1.4cm; height: 0.8cm; } }\n"
        'body { font-family: "DejaVu", Helvetica; font-size: 8.5pt; }\n'
        'code, pre { font-family: "DejaVuMono", Courier; font-size: 7.5pt; }\n'
        "h2 { -pdf-keep-with-next: true; }\n"
        "table { font-size: 7.5pt; }\n"
    )


def _allowed_resource(uri: str, rel: str) -> str:
    """xhtml2pdf's link callback: only embedded data and the bundled fonts, never a file or host
    named by a log (every such string is escaped anyway; this is the second lock)."""
    fonts = font_dir()
    if uri.startswith("data:"):
        return uri
    if fonts is not None and uri.startswith(fonts.as_posix() + "/") and uri.endswith(".ttf"):
        return uri
    return ""


def render_pdf(summary: dict[str, Any], figures: dict[str, str]) -> bytes:
    """The report as a paged PDF (A4): the same template and figures as the HTML."""
    html = _page(summary, figures, pdf_css=_pdf_css())
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the layout engine's own deprecations are not ours
        from xhtml2pdf import pisa  # imported here: only the PDF needs it

        quiet = logging.getLogger("xhtml2pdf")
        level = quiet.level
        quiet.setLevel(logging.CRITICAL)  # its notes on unsupported CSS go to the terminal
        try:
            # capacity -1: its buffers stay in memory (it does not close the temporary files
            # it would spill to)
            result = pisa.CreatePDF(html, dest=buf, link_callback=_allowed_resource, capacity=-1)
        finally:
            quiet.setLevel(level)
    if result.err:
        raise ReportError(f"the PDF report could not be laid out ({result.err} error(s))")
    return buf.getvalue()


def write_pdf(path: Path, summary: dict[str, Any], figures: dict[str, str]) -> None:
    """Write report.pdf atomically."""
    data = render_pdf(summary, figures)

    def write(p: Path) -> None:
        p.write_bytes(data)

    atomic_write(path, write)
