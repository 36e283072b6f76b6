"""A self-contained report.html (images as base64 data URIs) and summary.json for a run.

A section is a dict with any of: 'title' (str), 'text' (str, paragraphs split on blank lines),
'images' (paths, or (caption, path) pairs; .png/.gif/.jpg/.svg), and 'table' (a dict
{name: value}, a list of dicts (columns = their keys), or a list of rows whose first row is
the header).
"""
from __future__ import annotations

import base64
import datetime
import html
import math
import os

import numpy as np

from jaxskills.jsonio import write_json

_MIME = {".png": "image/png", ".gif": "image/gif", ".jpg": "image/jpeg", ".jpeg": "image/jpeg",
         ".svg": "image/svg+xml"}
_CSS = """body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}
h1{border-bottom:2px solid #444}h2{margin-top:1.6em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:.6em 0}td,th{border:1px solid #bbb;padding:2px 8px;
text-align:right;font-size:13px}th{background:#eee}td:first-child{text-align:left}
figure{display:inline-block;margin:.4em}img{max-width:100%}figcaption{font-size:12px;color:#555}"""


def data_uri(path) -> str:
    """The file at `path` as a base64 data URI."""
    ext = os.path.splitext(str(path))[1].lower()
    if ext not in _MIME:
        raise ValueError(f"unsupported image type '{ext}': {path}")
    with open(path, "rb") as f:
        return f"data:{_MIME[ext]};base64,{base64.b64encode(f.read()).decode('ascii')}"


def _fmt(v) -> str:
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return "nan" if math.isnan(v) else f"{v:.4g}"
    if isinstance(v, np.ndarray):
        return np.array2string(v, precision=3, threshold=20)
    return str(v)


def _table(t) -> str:
    if isinstance(t, dict):
        rows = [["", "value"]] + [[k, v] for k, v in t.items()]
    elif t and isinstance(t[0], dict):
        cols = list(dict.fromkeys(k for r in t for k in r))
        rows = [cols] + [[r.get(c, "") for c in cols] for r in t]
    else:
        rows = list(t)
    head = "".join(f"<th>{html.escape(_fmt(c))}</th>" for c in rows[0])
    body = "".join("<tr>" + "".join(f"<td>{html.escape(_fmt(c))}</td>" for c in r) + "</tr>"
                   for r in rows[1:])
    return f"<table><tr>{head}</tr>{body}</table>"


def _section(s) -> str:
    out = []
    if s.get("title"):
        out.append(f"<h2>{html.escape(s['title'])}</h2>")
    for para in str(s.get("text", "")).split("\n\n"):
        if para.strip():
            out.append(f"<p>{html.escape(para.strip())}</p>")
    if s.get("table") is not None:
        out.append(_table(s["table"]))
    for im in s.get("images", ()):
        cap, path = im if isinstance(im, (tuple, list)) else (os.path.basename(str(im)), im)
        out.append(f'<figure><img src="{data_uri(path)}" alt="{html.escape(cap)}">'
                   f"<figcaption>{html.escape(cap)}</figcaption></figure>")
    return "\n".join(out)


def write_report(run_dir, sections, title=None, filename="report.html") -> str:
    """Write `run_dir/report.html` from `sections` (see module doc). Returns its path."""
    title = title or f"jaxskills report: {os.path.basename(os.path.abspath(run_dir))}"
    stamp = datetime.datetime.now().isoformat(timespec="seconds")
    page = (f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>{html.escape(title)}"
            f"</title><style>{_CSS}</style></head><body>\n<h1>{html.escape(title)}</h1>\n"
            f"<p><small>generated {stamp}</small></p>\n"
            + "\n".join(_section(s) for s in sections) + "\n</body></html>\n")
    os.makedirs(run_dir, exist_ok=True)
    path = os.path.join(run_dir, filename)
    with open(path + ".tmp", "w", encoding="utf-8") as f:  # atomic, as the JSON files: no torn page
        f.write(page)
    os.replace(path + ".tmp", path)
    return path


def write_summary(run_dir, summary, filename="summary.json") -> str:
    """Write `summary` (numpy/jax arrays converted, NaN -> null) to run_dir/summary.json."""
    os.makedirs(run_dir, exist_ok=True)
    return write_json(os.path.join(run_dir, filename), summary, indent=2, sort_keys=True)
