"""Figures (like the paper's Figs. 4-15) and the Markdown/HTML report.

Per scenario four figures: last-trial positions and velocities against
their references, and the max |Error 1, 2| and |Error 3, 4| per trial on a
log axis.  :func:`write_report` writes ``report.md`` (figures linked) and
``report.html`` (figures embedded) with Table 2 beside the paper's values.
"""

import base64
import html
from pathlib import Path

import numpy as np

__all__ = ["scenario_figures", "write_report", "table2_rows"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def scenario_figures(result, out, prefix, title, fig_numbers=None):
    """Write the four figures of one scenario; return their file names.

    Parameters
    ----------
    result : ExperimentResult
    out : Path
        Output folder.
    prefix : str
        File name prefix (the scenario key).
    title : str
    fig_numbers : sequence of 4 int, optional
        The paper's figure numbers, quoted in the captions.

    Returns
    -------
    list of (file name, caption)
    """
    plt = _plt()
    from .metrics import ERROR_NAMES, error_history

    out = Path(out)
    recs = result.records
    if not recs:
        return []
    last = recs[-1]
    k = last.trial
    fig_numbers = fig_numbers or (None,) * 4
    free_wheel = result.experiment.configuration == "single-motor"
    files = []

    def cap(i, text):
        n = fig_numbers[i]
        return f"{text} (like the paper's Fig. {n})" if n else text

    for kind, cols, unit, i in (("positions", (0, 1), "rad", 0),
                                ("velocities", (2, 3), "rad/s", 1)):
        fig, axes = plt.subplots(2, 1, figsize=(7, 5.2), sharex=True)
        for ax, c in zip(axes, cols):
            label = ("theta", "theta", "omega", "omega")[c] + str(c % 2 + 1)
            ax.plot(last.t, last.y_ref[:, c], "r--", lw=1.6, label=f"{label} reference")
            ax.plot(last.t, last.y[:, c], "b", lw=0.9, label=f"{label}, trial {k}")
            ax.set_ylabel(f"{label} ({unit})")
            ax.grid(True, alpha=0.3)
            ax.legend(loc="upper right", fontsize=8)
            if free_wheel and c % 2 == 1:
                ax.set_title("wheel free: its reference is the design model's, not tracked",
                             fontsize=8)
        axes[-1].set_xlabel("t (s)")
        fig.suptitle(f"{title}: {kind}, trial {k}", fontsize=10)
        fig.tight_layout()
        name = f"{prefix}_{kind}.png"
        fig.savefig(out / name, dpi=100)
        plt.close(fig)
        files.append((name, cap(i, f"{title}: {kind} of trial {k} against the references")))

    max_abs, _ = error_history(recs)
    trials = np.arange(1, len(recs) + 1)
    for pair, i in (((0, 1), 2), ((2, 3), 3)):
        if free_wheel and pair == (0, 1):
            pair = (0,)
        if free_wheel and pair == (2, 3):
            pair = (2,)
        fig, ax = plt.subplots(figsize=(7, 3.6))
        for c in pair:
            ax.semilogy(trials, np.maximum(max_abs[:, c], 1e-300), "o-", ms=4,
                        label=f"max |{ERROR_NAMES[c]}|")
        thr = result.experiment.threshold
        ax.axhline(thr, color="0.5", ls=":", lw=1, label=f"{thr:g}")
        ax.set_xlabel("trial")
        ax.set_ylabel("max |error| (" + ("rad" if pair[0] < 2 else "rad/s") + ")")
        ax.set_xticks(trials if len(trials) <= 25 else trials[::5])
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(title, fontsize=10)
        fig.tight_layout()
        which = "position" if pair[0] < 2 else "velocity"
        name = f"{prefix}_{which}_errors.png"
        fig.savefig(out / name, dpi=100)
        plt.close(fig)
        names = " and ".join(ERROR_NAMES[c] for c in pair)
        files.append((name, cap(i, f"{title}: max |{names}| per trial")))
    return files


def _fmt(v):
    if v is None:
        return "-"
    if isinstance(v, str):
        return v
    return f"{v:.3g}"


def table2_rows(results, paper_table):
    """Rows of Table 2: scenario, error, paper, trial 1, last trial."""
    from .metrics import ERROR_NAMES

    rows = []
    for key, res in results.items():
        recs = res.records
        if not recs:
            continue
        first = np.max(np.abs(recs[0].error), axis=0)
        last = np.max(np.abs(recs[-1].error), axis=0)
        paper = paper_table.get(key, (None,) * 4)
        for j, name in enumerate(ERROR_NAMES):
            rows.append((key, name, paper[j], float(first[j]), float(last[j]), recs[-1].trial))
    return rows


def _md_table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_fmt(c).replace("|", "\\|") for c in row) + " |"
              for row in rows]
    return "\n".join(lines)


def _html_table(header, rows):
    out = ["<table><thead><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header)
           + "</tr></thead><tbody>"]
    for row in rows:
        out.append("<tr>" + "".join(f"<td>{html.escape(_fmt(c))}</td>" for c in row) + "</tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


def write_report(out, sections, title="Reproduction", intro="", tables=(), notes=()):
    """Write ``report.md`` and ``report.html``.

    Parameters
    ----------
    out : Path
    sections : list of (heading, text, figures)
        ``figures`` as returned by :func:`scenario_figures`.
    title : str
    intro : str
        Markdown paragraph(s) (kept as plain paragraphs in the HTML).
    tables : list of (caption, header, rows)
    notes : list of str
        Closing bullet points.

    Returns
    -------
    (Path, Path)
    """
    out = Path(out)
    md = [f"# {title}", "", intro, ""]
    body = [f"<h1>{html.escape(title)}</h1>"]
    body += [f"<p>{html.escape(p)}</p>" for p in intro.split("\n\n") if p.strip()]
    for caption, header, rows in tables:
        md += [f"**{caption}**", "", _md_table(header, rows), ""]
        body += [f"<p><b>{html.escape(caption)}</b></p>", _html_table(header, rows)]
    for heading, text, figures in sections:
        md += [f"## {heading}", "", text, ""]
        body += [f"<h2>{html.escape(heading)}</h2>"]
        body += [f"<p>{html.escape(p)}</p>" for p in text.split("\n\n") if p.strip()]
        for name, caption in figures:
            md += [f"![{caption}]({name})", "", f"*{caption}*", ""]
            data = base64.b64encode((out / name).read_bytes()).decode()
            body.append(f'<figure><img alt="{html.escape(caption)}" '
                        f'src="data:image/png;base64,{data}"/>'
                        f"<figcaption>{html.escape(caption)}</figcaption></figure>")
    if notes:
        md += ["## Notes", ""] + [f"- {n}" for n in notes] + [""]
        body += ["<h2>Notes</h2><ul>"] + [f"<li>{html.escape(n)}</li>" for n in notes] + ["</ul>"]
    md_path, html_path = out / "report.md", out / "report.html"
    md_path.write_text("\n".join(md))
    style = ("body{font-family:sans-serif;max-width:60em;margin:2em auto;line-height:1.4}"
             "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;"
             "padding:.2em .6em;text-align:right}img{max-width:100%}"
             "figcaption{font-style:italic;font-size:90%}")
    html_path.write_text("<!DOCTYPE html><html><head><meta charset='utf-8'>"
                         f"<title>{html.escape(title)}</title><style>{style}</style></head>"
                         "<body>" + "\n".join(body) + "</body></html>")
    return md_path, html_path
