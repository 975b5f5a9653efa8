"""One-command report: run every study under ``studies/`` and write ``index.html``.

A study is a small Python file in the ``studies/`` folder with

* ``TITLE`` (str) and ``ORDER`` (int, position in the report),
* ``run(out_dir: pathlib.Path, quick: bool) -> list[Artifact]``,

that uses only the public library API.  :func:`run_report` runs them in order
(with a progress line per study), collects their figures (PNG + PDF) and
tables (CSV), and writes a self-contained ``index.html`` with each figure and
its caption, each table, the model files and parameter values used, and the
package versions.  A study that fails is reported in the index with its error
and the others still run.  The studies run inside one
:func:`~iehec_ocp.simulation.memo.memoized_runs` block: a simulation one study
has computed is not computed again by another.
"""

from __future__ import annotations

import csv
import html
import importlib.util
import platform
import time
import traceback
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

from iehec_ocp.io.files import write_atomic
from iehec_ocp.simulation.memo import memoized_runs

__all__ = ["Artifact", "StudyOutcome", "discover_studies", "run_report", "default_studies_dir"]


@dataclass(frozen=True)
class Artifact:
    """A figure or table produced by a study.

    Attributes
    ----------
    kind : str
        ``"figure"`` (``path`` is the PNG; a PDF of the same stem sits beside
        it) or ``"table"`` (``path`` is a CSV).
    path : pathlib.Path
        The file.
    caption : str
        Caption; figures name the thesis figure they correspond to.
    """

    kind: str
    path: Path
    caption: str


@dataclass
class StudyOutcome:
    """What one study produced (or why it failed).

    Attributes
    ----------
    name : str
        Study file stem.
    title : str
        Study title.
    artifacts : list of Artifact
        Figures and tables written.
    seconds : float
        Wall time [s].
    error : str
        Why it failed (empty: it did not).
    models : list of str
        Model files it used.
    """

    name: str
    title: str
    artifacts: list[Artifact] = field(default_factory=list)
    seconds: float = 0.0
    error: str = ""
    models: list[str] = field(default_factory=list)


def default_studies_dir() -> Path:
    """The bundled ``studies/`` folder, never the working directory's.

    Installed with the package, or the source tree's (:func:`~iehec_ocp.io.bundled.bundled_file`).

    Returns
    -------
    Path
        The folder.
    """
    from iehec_ocp.io.bundled import bundled_file

    return bundled_file("studies")


def discover_studies(folder: str | Path):
    """Import every study file of ``folder``; return (name, module) sorted by ``ORDER``.

    Parameters
    ----------
    folder : str or Path
        Folder of the study files.

    Returns
    -------
    list of tuple
        ``(name, module)`` pairs, sorted by the modules' ``ORDER``.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"no studies folder {folder}")
    mods = []
    for path in sorted(folder.glob("*.py")):
        if path.name.startswith("_"):
            continue
        spec = importlib.util.spec_from_file_location(f"iehec_ocp_study_{path.stem}", path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        if callable(getattr(mod, "run", None)):
            mods.append((path.stem, mod))
    return sorted(mods, key=lambda m: (getattr(m[1], "ORDER", 100), m[0]))


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in ("iehec-ocp", "casadi", "control", "numpy", "scipy", "matplotlib", "tqdm", "tomli-w"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def _table_html(path: Path, max_rows: int = 60) -> str:
    with path.open() as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return "<p>(empty table)</p>"
    head, body = rows[0], rows[1:]

    def fmt(v: str) -> str:
        try:
            x = float(v)
        except ValueError:
            return html.escape(v)
        return f"{x:.4g}"

    out = ["<table><thead><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr></thead><tbody>"]
    for r in body[:max_rows]:
        out.append("<tr>" + "".join(f"<td>{fmt(v)}</td>" for v in r) + "</tr>")
    out.append("</tbody></table>")
    if len(body) > max_rows:
        out.append(f"<p>({len(body) - max_rows} more rows in the CSV file)</p>")
    return "".join(out)


def _index_html(outcomes: list[StudyOutcome], out: Path, quick: bool, total: float) -> str:
    css = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}"
           "figure{margin:1.5em 0}figure img{max-width:100%;border:1px solid #ddd}"
           "figcaption{font-size:.92em;color:#444}table{border-collapse:collapse;font-size:.8em;margin:1em 0}"
           "td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}th{background:#f3f3f3}"
           ".error{color:#a00;white-space:pre-wrap;font-family:monospace}pre{background:#f7f7f7;padding:.5em;"
           "overflow-x:auto;font-size:.8em}")
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>iehec-ocp report</title>"
             f"<style>{css}</style></head><body>",
             "<h1>iehec-ocp report</h1>",
             f"<p>{'Quick (coarse) settings' if quick else 'Full settings'}; generated "
             f"{time.strftime('%Y-%m-%d %H:%M:%S')} in {total:.0f} s.</p><h2>Contents</h2><ol>"]
    for o in outcomes:
        parts.append(f"<li><a href='#{o.name}'>{html.escape(o.title)}</a>"
                     + (" (failed)" if o.error else "") + "</li>")
    parts.append("</ol>")
    n_fig = 0
    for o in outcomes:
        parts.append(f"<h2 id='{o.name}'>{html.escape(o.title)}</h2><p>study <code>studies/{o.name}.py</code>, "
                     f"{o.seconds:.1f} s</p>")
        if o.error:
            parts.append(f"<p class='error'>{html.escape(o.error)}</p>")
        for a in o.artifacts:
            rel = a.path.relative_to(out).as_posix()
            if a.kind == "figure":
                n_fig += 1
                pdf = a.path.with_suffix(".pdf").relative_to(out).as_posix()
                parts.append(f"<figure><img src='{rel}' alt='{html.escape(a.caption)}'><figcaption>Figure "
                             f"{n_fig}. {html.escape(a.caption)} (<a href='{pdf}'>PDF</a>)</figcaption></figure>")
            else:
                parts.append(f"<h3>{html.escape(a.caption)}</h3><p><a href='{rel}'>{rel}</a></p>"
                             + _table_html(a.path))
    parts.append("<h2>Model files and parameter values</h2>")
    models = sorted({m for o in outcomes for m in o.models})
    for m in models:
        p = Path(m)
        text = p.read_text() if p.exists() else "(missing)"
        parts.append(f"<h3>{html.escape(m)}</h3><pre>{html.escape(text)}</pre>")
    parts.append("<h2>Package versions</h2><table>" + "".join(
        f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in _versions().items())
        + "</table></body></html>")
    return "\n".join(parts)


def run_report(out: str | Path = "report", *, quick: bool = False, studies_dir: str | Path | None = None,
               only: list[str] | None = None, progress: bool = True) -> tuple[Path, list[StudyOutcome]]:
    """Run every study and write ``<out>/index.html``.

    Parameters
    ----------
    out : path
        Report folder (each study writes into ``<out>/<study>/``).
    quick : bool
        Coarse settings (minutes on a laptop) instead of publication quality.
    studies_dir : path, optional
        Folder of the study files (default :func:`default_studies_dir`).
    only : list of str, optional
        Run only these studies (by file stem).
    progress : bool
        Print a line per study.

    Returns
    -------
    index : pathlib.Path
        The written ``index.html``.
    outcomes : list of StudyOutcome
        What each study produced.
    """
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    studies = discover_studies(studies_dir or default_studies_dir())
    if only:
        unknown = sorted(set(only) - {n for n, _ in studies})
        if unknown:
            raise ValueError(f"unknown studies {unknown}; studies are {[n for n, _ in studies]}")
        studies = [(n, m) for n, m in studies if n in only]
    outcomes = []
    t_all = time.perf_counter()
    with memoized_runs() as memo:
        _run_studies(studies, out, quick, progress, outcomes)
    total = time.perf_counter() - t_all
    if progress:
        print(f"report ({'quick' if quick else 'full'} settings): {len(outcomes)} studies in {total:.1f} s wall"
              + "".join(f"; {o.name} {o.seconds:.1f} s" for o in outcomes)
              + f"; {memo.hits} simulation(s) taken from an earlier study instead of recomputed", flush=True)
    index = write_atomic(out / "index.html", _index_html(outcomes, out, quick, total))
    return index, outcomes


def _run_studies(studies, out: Path, quick: bool, progress: bool, outcomes: list[StudyOutcome]) -> None:
    """Run the studies in order, appending their outcomes (a failed study does not stop the others)."""
    for k, (name, mod) in enumerate(studies, start=1):
        title = getattr(mod, "TITLE", name)
        if progress:
            print(f"[{k}/{len(studies)}] {title} ...", flush=True)
        o = StudyOutcome(name, title, models=list(getattr(mod, "MODELS", [])))
        t0 = time.perf_counter()
        try:
            o.artifacts = list(mod.run(out / name, quick))
        except Exception as exc:  # noqa: BLE001 - a failed study is reported, the others run
            o.error = f"{type(exc).__name__}: {exc}\n" + traceback.format_exc(limit=4)
        o.seconds = time.perf_counter() - t0
        if progress:
            status = "FAILED: " + o.error.splitlines()[0] if o.error else f"{len(o.artifacts)} artifacts"
            print(f"[{k}/{len(studies)}] {title}: {status} ({o.seconds:.1f} s)", flush=True)
        outcomes.append(o)
