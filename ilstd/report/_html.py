"""The batch's static report page ``index.html`` (relative links only, no network resources)."""
from __future__ import annotations

import html
import math
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["write_index", "format_value"]

_FIT_LABELS = {"primary": "fit", "ggx": "GGX (γ = 2)", "beckmann": "Beckmann (γ = ∞)"}
_IMAGES = (("slices", "in-plane slices: measured (dots), fits (lines)"),
           ("polar", "polar lobes, f_r cos θo"))
_RENDERS = (("render_measured", "measured"), ("render_fit", "fitted ilstd"),
            ("render_diff", "|measured − fitted|"))
_STYLE = """
body { font-family: sans-serif; margin: 1.5em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.9em; }
td, th { border: 1px solid #ccc; padding: 0.2em 0.5em; text-align: right; }
th:first-child, td:first-child { text-align: left; }
section { border-top: 2px solid #888; margin-top: 1.5em; }
figure { display: inline-block; margin: 0.3em; vertical-align: top; }
figcaption { font-size: 0.8em; text-align: center; }
img { max-width: 100%; }
img.render { width: 192px; image-rendering: pixelated; }
td.error, .error { color: #a00; text-align: left; }
"""


def format_value(v: Any, err: Any = None) -> str:
    """``v`` with 4 significant digits (∞ for inf), and ``± err`` when ``err`` is given."""
    def f(x):
        return "∞" if isinstance(x, float) and math.isinf(x) else f"{x:.4g}"
    return f(v) if err is None else f"{f(v)} ± {f(err)}"


def _fit_table(fits: Mapping[str, Mapping[str, Any]]) -> str:
    head = ("<tr><th>fit</th><th>σ</th><th>γ</th><th>ni</th><th>Kd (R, G, B)</th>"
            "<th>log-cos RMSE</th><th>rel. L2 (cos)</th></tr>")
    rows = []
    for key, label in _FIT_LABELS.items():
        fit = fits[key]
        p, e, m = fit["params"], fit["stderr"], fit["metrics"]
        kd = ", ".join(format_value(v, s) for v, s in zip(p["kd"], e["kd"]))
        cells = [label] + [f"{format_value(p[n])} (fixed)" if n in fit["fixed"] else
                           format_value(p[n], e[n]) for n in ("sigma", "gamma", "ni")] + [
            kd, format_value(m["log_cos_rmse"]), format_value(m["rel_l2_cos"])]
        rows.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>")
    return "<table>" + head + "".join(rows) + "</table>"


def _figure(src: str, caption: str, css_class: str = "") -> str:
    cls = f' class="{css_class}"' if css_class else ""
    return (f'<figure><img{cls} src="{html.escape(src)}" alt="{html.escape(caption)}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>")


def _section(record: Mapping[str, Any]) -> str:
    name = html.escape(record["name"])
    if record["status"] != "ok":
        return (f'<section id="{name}"><h2>{name}</h2><p class="error">failed: '
                f'{html.escape(record.get("error", ""))}</p></section>')
    images = record["images"]
    parts = [f'<section id="{name}"><h2>{name}</h2>',
             f"<p>{html.escape(record.get('description', ''))} ({record['samples']} of "
             f"{record['samples_total']} samples fitted; image-space difference "
             f"{format_value(record['image_rel_diff'])}, noise floor "
             f"{format_value(record['image_rel_noise'])})</p>",
             _fit_table(record["fits"]), "<div>"]
    parts += [_figure(images[k], c) for k, c in _IMAGES]
    parts.append("</div><div>")
    parts += [_figure(images[k], c, "render") for k, c in _RENDERS]
    parts.append("</div></section>")
    return "\n".join(parts)


def _overview(records: Sequence[Mapping[str, Any]]) -> str:
    rows = []
    for r in records:
        name = html.escape(r["name"])
        if r["status"] == "ok":
            p = r["fits"]["primary"]
            m = p["metrics"]
            cells = [f'<a href="#{name}">{name}</a>', "ok", format_value(p["params"]["gamma"]),
                     format_value(m["log_cos_rmse"]), format_value(r["fits"]["ggx"]["metrics"]["log_cos_rmse"]),
                     format_value(r["fits"]["beckmann"]["metrics"]["log_cos_rmse"]),
                     format_value(r["image_rel_diff"]), format_value(r["image_rel_noise"])]
            cells = [cells[0]] + [html.escape(c) for c in cells[1:]]
        else:
            cells = [f'<a href="#{name}">{name}</a>', "error"]
            rows.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells)
                        + f'<td class="error" colspan="6">{html.escape(r.get("error", ""))}</td></tr>')
            continue
        rows.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    head = ("<tr><th>material</th><th>status</th><th>γ</th><th>log-cos RMSE (fit)</th>"
            "<th>GGX</th><th>Beckmann</th><th>image diff.</th><th>noise floor</th></tr>")
    return "<table>" + head + "".join(rows) + "</table>"


def write_index(path: str, records: Sequence[Mapping[str, Any]]) -> None:
    """Write the report page: an overview table, then per material the fit table (value ±
    standard error), the slice and polar figures and the three renders."""
    body = "\n".join(_section(r) for r in records)
    page = (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f"<title>ilstd fit report</title><style>{_STYLE}</style></head><body>\n"
            f"<h1>ilstd fit report</h1>\n<p>IL-STD fits of {len(records)} measured file(s). "
            f"Metrics: log-cos RMSE of ln(1 + cos θi f) (Löw et al. 2012); relative L2 of f cos θo; image "
            f"difference Σ|a − b| / Σ a over the sphere's pixels (a measured, b fitted render), "
            f"and its noise floor, the same between two renders of the measured material. "
            f"The difference image shows mean<sub>RGB</sub>|a − b| relative to the mean measured "
            f"value (white = 50 %).</p>\n{_overview(records)}\n{body}\n</body></html>\n")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(page)
