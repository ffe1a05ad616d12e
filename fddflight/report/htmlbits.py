"""Small HTML helpers of the report (escaping, tables, embedded images, notes)."""

from __future__ import annotations

import base64
import html
import re
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from fddflight.evidence.encoding import fmt_num

__all__ = ["CSS"]


def _esc(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _png_b64(path: Path) -> str:
    return base64.b64encode(path.read_bytes()).decode("ascii")


def _img(b64: str, alt: str) -> str:
    return f'<img alt="{_esc(alt)}" src="data:image/png;base64,{b64}">'


def _table(df: pd.DataFrame | None, *, digits: int = 4) -> str:
    if df is None or not len(df.columns):
        return "<p class='na'>empty</p>"

    def fmt(v: Any) -> str:
        if isinstance(v, float | np.floating):
            return fmt_num(v, digits, nan="-")  # the one number format of every output
        return str(v)

    head = "".join(f"<th>{_esc(c)}</th>" for c in df.columns)
    body = []
    for row in df.itertuples(index=False):
        body.append("<tr>" + "".join(f"<td>{_esc(fmt(v))}</td>" for v in row) + "</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _not_run(what: str, how: str = "") -> str:
    return f"<p class='na'>{_esc(what)}: not run{(' (' + _esc(how) + ')') if how else ''}.</p>"


def _error(what: str, exc: BaseException) -> str:
    return (
        f"<p class='err'>{_esc(what)} could not be drawn: {_esc(type(exc).__name__)}: "
        f"{_esc(str(exc).splitlines()[0] if str(exc) else '')}</p>"
    )


def _slug(label: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in label)


CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:2em auto;
max-width:1200px;padding:0 1em;color:#222;line-height:1.4}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}
table{border-collapse:collapse;margin:.5em 0;font-size:.88em}
th,td{border:1px solid #ccc;padding:.2em .5em;text-align:right}
th{background:#f0f0f0}td:first-child,th:first-child{text-align:left}
.pass{color:#0a6b0a;font-weight:bold}.fail{color:#b00;font-weight:bold}.skip{color:#777}
.na{color:#777;font-style:italic}.err{color:#b00}
pre{background:#f7f7f7;border:1px solid #ddd;padding:.6em;overflow:auto;font-size:.8em;
max-height:40em}img{max-width:100%;height:auto;border:1px solid #eee}
nav a{margin-right:1em}figure{margin:1em 0}figcaption{font-size:.85em;color:#555}
"""


def _inline(text: str) -> str:
    """Escaped text with Markdown `code` and **bold** spans."""
    out = _esc(text)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    return re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", out)
