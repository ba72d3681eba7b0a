"""``results/index.html``: one static page of a ``wacrobot run`` (no server, no network).

The page holds the run's settings, the summary table (the same columns as ``summary.md``),
and per scenario its figures, its animation and links to ``result.csv``, ``metrics.json`` and
``run.log``. Every reference is a relative path inside the results folder, the style sheet is
inline and there is no script: the folder can be zipped, mailed or opened from disk as is.
"""
from __future__ import annotations

import html
from pathlib import Path

__all__ = ["write_index", "PAGE_NAME", "IMAGE_FILES", "DATA_FILES"]

PAGE_NAME = "index.html"
#: Images of a scenario folder, in page order, with their captions.
IMAGE_FILES = (
    ("animation.gif", "animation (1 s of simulation per second)"),
    ("snapshots.png", "superimposed snapshots, later poses darker"),
    ("responses.png", "positions, velocities and torques"),
    ("tracking_errors.png", "tracking errors"),
    ("trajectories.png", "desired and calculated trajectories"),
)
#: Files of a scenario folder the page links to, with what they are.
DATA_FILES = (
    ("result.csv", "every recorded variable and the tracking errors, one row per step"),
    ("metrics.json", "errors, peak torques, times, units of every CSV column"),
    ("run.log", "start values and every FMU message"),
)

_STYLE = """
body { font-family: sans-serif; margin: 1.5em auto; max-width: 1150px; color: #222;
       line-height: 1.4; padding: 0 1em; }
h1 { font-size: 1.5em; } h2 { font-size: 1.25em; margin-top: 2em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.8em 0; font-size: 0.92em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.55em; text-align: right; }
th { background: #f0f0f0; } td:first-child, th:first-child { text-align: left; }
table.settings td { text-align: left; }
figure { margin: 0.8em 0; } figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { font-size: 0.9em; color: #555; }
.failed { color: #b00; font-weight: bold; }
nav a { margin-right: 1em; }
"""


def _e(value) -> str:
    return html.escape(str(value), quote=True)


def _table_html(markdown_table: str) -> str:
    """A Markdown pipe table (``metrics_table``'s output) as an HTML table."""
    lines = [line.strip() for line in markdown_table.strip().splitlines() if line.strip()]
    cells = [[c.strip() for c in line.strip("|").split("|")] for line in lines]
    head, body = cells[0], [row for row in cells[2:]]
    out = ['<table class="summary">', "<thead><tr>"]
    out += [f"<th>{_e(h)}</th>" for h in head]
    out.append("</tr></thead><tbody>")
    for row in body:
        out.append("<tr>")
        for i, value in enumerate(row):
            if i == 0:
                name = value.strip("`")
                out.append(f'<td><a href="#{_e(name)}">{_e(name)}</a></td>')
            else:
                css = ' class="failed"' if value == "failed" else ""
                out.append(f"<td{css}>{_e(value)}</td>")
        out.append("</tr>")
    out.append("</tbody></table>")
    return "".join(out)


def _settings_html(settings: dict) -> str:
    rows = "".join(f"<tr><td>{_e(k)}</td><td>{_e(v)}</td></tr>" for k, v in settings.items())
    return f'<table class="settings"><tbody>{rows}</tbody></table>'


def _scenario_html(out: Path, metrics: dict) -> str:
    name = metrics["scenario"]
    folder = out / name
    parts = [f'<h2 id="{_e(name)}">{_e(name)}</h2>',
             f"<p>{_e(metrics.get('description') or '')}</p>"]
    if metrics.get("status") != "ok":
        parts.append(f'<p class="failed">failed: {_e(metrics.get("message"))}</p>')
    links = [f'<li><a href="{_e(name)}/{_e(f)}">{_e(f)}</a>: {_e(what)}</li>'
             for f, what in DATA_FILES if (folder / f).is_file()]
    parts.append(f"<ul>{''.join(links)}</ul>")
    seconds = metrics.get("stage_seconds") or {}
    if seconds:
        parts.append("<p>" + ", ".join(f"{_e(k)} {v:.2f} s" for k, v in seconds.items())
                     + "</p>")
    for f, caption in IMAGE_FILES:
        if (folder / f).is_file():
            parts.append(f'<figure><img src="{_e(name)}/{_e(f)}" alt="{_e(name)}: '
                         f'{_e(caption)}"><figcaption>{_e(caption)}</figcaption></figure>')
    return "\n".join(parts)


def write_index(out_dir, rows, summary_table, settings) -> Path:
    """Write ``out_dir/index.html`` for the scenario metrics ``rows``; return its path.

    Parameters
    ----------
    out_dir : path-like
        The results folder (one sub-folder per scenario).
    rows : list of dict
        The scenarios' metrics (``metrics.json`` contents), in run order.
    summary_table : str
        The Markdown summary table (``summary.md``), shown as an HTML table.
    settings : dict
        Run settings to show (label -> value), e.g. coupling, step, FMUs, times.
    """
    out = Path(out_dir)
    nav = "".join(f'<a href="#{_e(m["scenario"])}">{_e(m["scenario"])}</a>' for m in rows)
    body = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        "<title>wacrobot run: results</title>",
        f"<style>{_STYLE}</style></head><body>",
        "<h1>wacrobot run: results</h1>",
        f"<nav>{nav}</nav>",
        "<h2 id=\"summary\">Summary</h2>",
        "<p>Errors are simulated minus reference (absolute values); <em>final</em> is at the "
        "stop time. Also in <a href=\"summary.md\">summary.md</a> and "
        "<a href=\"summary.json\">summary.json</a>.</p>",
        _table_html(summary_table),
        "<h2 id=\"settings\">Settings</h2>",
        _settings_html(settings),
    ]
    body += [_scenario_html(out, m) for m in rows]
    body.append("</body></html>")
    path = out / PAGE_NAME
    path.write_text("\n".join(body) + "\n", encoding="utf-8")
    return path
