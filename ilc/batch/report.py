"""The report of a batch: what the latest plan swept and what its experiments reached.

:func:`write_report` reads a results :class:`~ilc.batch.store.Store` and writes
``report.md``, ``report.html`` and PNG figures for the store's latest plan and
every stored experiment.  Per experiment it uses

* the **final error**: the largest, over the error channels that count for its
  configuration (:attr:`ilc.plant.vocabulary.Actuation.error_channels`), of the
  last completed trial's max |error|, split into a position error (Errors 1, 2,
  rad) and a velocity error (Errors 3, 4, rad/s);
* the **trials to reach**: the first trial whose stored ``reached`` is true
  (None if none is);
* **converged**: done, and ``reached`` at its last trial.

The figures depend on what the plan swept:

* one grid axis (no random table): final position and velocity error and the
  trials to reach against the axis value, one marker per experiment
  (non-numeric values as categories);
* two grid axes: a heat map of log10 of the final position error over axis 1
  x axis 2 (the median over the samples when there is a random table), the
  cells without a done experiment hatched and marked with their status;
* more than two grid axes: no figure of the grid, a table per grid point;
* random samples: convergence bands, the median and the 5-95 % band over the
  samples of the max position error per trial, one band per grid point up to
  :data:`MAX_BANDS` grid points (the overall band above), and the fraction
  converged per grid point in a table.

Every report ends with the best and the worst done experiments by final
position error and the diverged and failed ones with their messages.
"""

from __future__ import annotations

import itertools
import json
import math
import textwrap
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..plant.vocabulary import ERROR_NAMES, ERROR_UNITS, N_STATES, Actuation
from ..reports.render import Document, fmt, pyplot
from .outcome import STATUSES
from .store import Store

__all__ = ["write_report", "FIGURES", "MAX_BANDS", "RANKED", "MESSAGE_LENGTH"]

#: the figures' file names in the output folder, by kind
FIGURES = {"axis": "report_final_error.png", "heatmap": "report_heatmap.png",
           "bands": "report_bands.png"}
#: most grid points drawn as bands of their own (above: the overall band only)
MAX_BANDS = 6
#: experiments in each of the best and worst tables
RANKED = 5
#: longest message in the table of diverged and failed experiments (characters)
MESSAGE_LENGTH = 200
#: most rows of the per-grid-point and the diverged/failed tables
MAX_ROWS = 100

_POSITION = tuple(range(N_STATES // 2))         # Errors 1, 2 (rad); 3, 4 are velocities
_UNITS = (ERROR_UNITS[_POSITION[0]], ERROR_UNITS[N_STATES // 2])
_BAND = (5.0, 95.0)
_MAX_ANNOTATED = 225                             # heat map cells annotated up to this many
_DPI = 100


# ------------------------------------------------------------------ data
@dataclass(frozen=True)
class _Sweep:
    """What the latest plan swept (empty when the store has no batch)."""

    name: str
    base: dict
    grid: dict
    random: dict
    samples: int | None
    method: str | None
    seed: int | None
    started: bool

    @property
    def axes(self) -> list[str]:
        return list(self.grid) + list(self.random)

    @property
    def planned(self) -> int:
        return math.prod(len(v) for v in self.grid.values()) * (self.samples or 1)


@dataclass(frozen=True)
class _Experiment:
    """One stored experiment, summarised for the report."""

    name: str
    status: str
    configuration: str
    params: dict
    error: str | None
    planned: int | None
    target: tuple[float, float] | None
    trial_numbers: np.ndarray
    position: np.ndarray         # max position error per completed trial (counting channels)
    velocity: np.ndarray
    reach: int | None
    converged: bool
    point: tuple[int, ...] | None = None     # indices into the plan's grid lists

    @property
    def final_position(self) -> float | None:
        return float(self.position[-1]) if len(self.position) else None

    @property
    def final_velocity(self) -> float | None:
        return float(self.velocity[-1]) if len(self.velocity) else None


def _sweep(store: Store) -> _Sweep:
    """The latest batch's plan as a :class:`_Sweep`."""
    batches = store.batches()
    if not batches:
        return _Sweep("(no plan)", {}, {}, {}, None, None, None, started=False)
    plan = batches[-1]["plan"] or {}
    random = dict(plan.get("random") or {})
    settings = {k: random.pop(k, None) for k in ("samples", "method", "seed")}
    if not random:
        settings = dict.fromkeys(settings)
    return _Sweep(str(plan.get("name", batches[-1]["name"])), dict(plan.get("base") or {}),
                  dict(plan.get("grid") or {}), random, started=True, **settings)


def _actuation(experiment: dict) -> Actuation:
    return Actuation.parse(experiment.get("configuration", Actuation.FULL.value))


def _summarise(row: dict, metrics: list[dict], sweep: _Sweep) -> _Experiment:
    """One experiment row of the store and its trials as an :class:`_Experiment`."""
    exp = row.get("experiment") or {}
    channels = _actuation(exp).error_channels
    pos = [c for c in channels if c in _POSITION]
    vel = [c for c in channels if c not in _POSITION]
    errors = np.array([m["max_abs_error"] for m in metrics], dtype=float).reshape(-1, N_STATES)
    target = exp.get("target")
    reach = next((int(m["trial"]) for m in metrics if m.get("reached")), None)
    params = row.get("params") or {}
    return _Experiment(
        name=str(row["name"]), status=str(row["status"]),
        configuration=_actuation(exp).value, params=params, error=row.get("error"),
        planned=exp.get("trials"),
        target=(float(target[0]), float(target[1])) if target else None,
        trial_numbers=np.array([int(m["trial"]) for m in metrics], dtype=int),
        position=errors[:, pos].max(axis=1) if pos else np.zeros(len(errors)),
        velocity=errors[:, vel].max(axis=1) if vel else np.zeros(len(errors)),
        reach=reach,
        converged=row["status"] == "done" and bool(metrics) and bool(metrics[-1].get("reached")),
        point=_point(params, sweep))


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def _point(params: dict, sweep: _Sweep) -> tuple[int, ...] | None:
    """Indices of an experiment's values in the plan's grid lists; None if not of the plan."""
    if not sweep.started or set(params) != set(sweep.axes):
        return None
    point = []
    for key, values in sweep.grid.items():
        keys = [_canonical(v) for v in values]
        if key not in params or _canonical(params[key]) not in keys:
            return None
        point.append(keys.index(_canonical(params[key])))
    return tuple(point)


# ----------------------------------------------------------------- text
def _value_text(value: Any) -> str:
    """A swept value for prose, tables and tick labels (numbers through :func:`fmt`)."""
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_value_text(v) for v in value) + "]"
    if isinstance(value, dict):
        return _canonical(value)
    return fmt(value)


def _point_label(point: tuple[int, ...], sweep: _Sweep) -> str:
    return ", ".join(f"{k} = {_value_text(v[i])}"
                     for (k, v), i in zip(sweep.grid.items(), point, strict=True))


def _percent(k: int, n: int) -> str:
    return fmt(100.0 * k / n) if n else "-"


def _distribution(spec: dict) -> str:
    (kind, (a, b)), = spec.items()
    if kind == "uniform":
        return f"uniform on [{fmt(a)}, {fmt(b)}]"
    return f"normal, mean {fmt(a)}, standard deviation {fmt(b)}"


def _swept_bullets(sweep: _Sweep) -> list[str]:
    """What the plan swept, one bullet per grid axis and random key, then the sampling."""
    items = [f"base: {', '.join(f'`{k}` = {_value_text(v)}' for k, v in sweep.base.items())}"
             ] if sweep.base else []
    items += [f"grid `{k}`: {', '.join(_value_text(x) for x in v)} ({fmt(len(v))} values)"
              for k, v in sweep.grid.items()]
    items += [f"random `{k}`: {_distribution(spec)}" for k, spec in sweep.random.items()]
    if sweep.random:
        items.append(f"random: {fmt(sweep.samples)} samples by {fmt(sweep.method)}, seed "
                     f"{fmt(sweep.seed)}" + (", the same samples at every grid point"
                                             if sweep.grid else ""))
    return items or ["nothing swept: the base experiment only"]


def _header(doc: Document, sweep: _Sweep, counts: dict[str, int], rows: list) -> None:
    total = sum(counts.values())
    stored = ", ".join(f"{fmt(counts.get(s, 0))} {s}" for s in STATUSES)
    if not sweep.started:
        doc.paragraph(f"No batch has been started in this store. Stored: {stored}, "
                      f"{fmt(total)} in total.")
        return
    outside = sum(e.point is None for e in rows)
    doc.paragraph(
        f"Plan **{sweep.name}**, {fmt(sweep.planned)} planned experiments. Stored: {stored}, "
        f"{fmt(total)} in total" + (f" ({fmt(outside)} of them not of this plan, e.g. from an "
                                    f"earlier version of it: in the tables, not the figures)"
                                    if outside else "") + ". Swept:")
    doc.bullets(_swept_bullets(sweep))


def _definitions(rows: list[_Experiment]) -> str:
    counting = "; ".join(
        f"{c}: {', '.join(ERROR_NAMES[i] for i in Actuation.parse(c).error_channels)}"
        for c in sorted({e.configuration for e in rows}))
    targets = sorted({e.target for e in rows if e.target})
    shown = "; ".join(f"position {fmt(p)} {_UNITS[0]} and velocity {fmt(v)} {_UNITS[1]}"
                      for p, v in targets[:3]) + ("; ..." if len(targets) > 3 else "")
    converged = sum(e.converged for e in rows)
    return (f"Final error: the largest max |error| of the last completed trial over the errors "
            f"that count ({counting}); position errors in {_UNITS[0]}, velocity errors in "
            f"{_UNITS[1]}. Trials to reach: the first trial that met the experiment's target"
            + (f" ({shown})" if targets else "") + ". "
            f"Converged (done, and the target met at the last trial): {fmt(converged)} of "
            f"{fmt(len(rows))} experiments ({_percent(converged, len(rows))} %).")


# -------------------------------------------------------------- figures
def _title(text: str) -> str:
    """A figure title wrapped so that it is never clipped."""
    return textwrap.fill(text, 72)


def _save(fig: Any, out: Path, kind: str) -> str:
    plt = pyplot()
    name = FIGURES[kind]
    fig.savefig(out / name, dpi=_DPI)
    plt.close(fig)
    return name


def _legend(ax: Any) -> None:
    """The legend outside the axes, on the right: it never hides a curve."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)


def _int_ticks(n: int) -> list[int]:
    """Integer ticks 1..n, at most about a dozen."""
    step = max(1, math.ceil(n / 12))
    return list(range(1, n + 1, step))


def _positive(v: float | None) -> bool:
    return v is not None and math.isfinite(v) and v > 0


def _target_lines(ax: Any, rows: list[_Experiment], index: int, what: str) -> None:
    """The experiments' distinct targets (position: index 0) as labelled horizontal lines."""
    targets = sorted({e.target[index] for e in rows if e.target and e.target[index] > 0})
    styles = (":", "--", "-.")
    for t, ls in zip(targets, itertools.cycle(styles)):
        ax.axhline(t, color="0.35", ls=ls, lw=1.2,
                   label=f"{what} target {fmt(t)} {_UNITS[index]}")


def _axis_positions(values: list) -> tuple[list[float], bool, bool]:
    """x positions of a grid axis's values, whether categorical, whether on a log scale."""
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool)
                  and math.isfinite(v) for v in values)
    if not numeric:
        return [float(i) for i in range(len(values))], True, False
    xs = [float(v) for v in values]
    log = min(xs) > 0 and max(xs) / min(xs) >= 10
    return xs, False, log


def _set_axis(ax: Any, key: str, values: list) -> list[float]:
    """Ticks and label of the grid axis ``key`` on the x axis; the values' x positions."""
    plt = pyplot()
    xs, categorical, log = _axis_positions(values)
    if log:
        ax.set_xscale("log")
    if categorical or len(values) <= 15:
        ax.set_xticks(xs, [_value_text(v) for v in values],
                      rotation=30 if len(values) > 6 else 0)
        ax.xaxis.set_minor_locator(plt.NullLocator())
    if categorical:
        ax.set_xlim(-0.5, len(values) - 0.5)
    ax.set_xlabel(key + (" (categories)" if categorical else ""))
    return xs


def _final_panel(ax: Any, rows: list[_Experiment], xs: list[float], index: int) -> None:
    """Final position (index 0) or velocity (1) error of each experiment against the axis."""
    what = ("position", "velocity")[index]
    styles = {"done": ("o", "C0", "done"),
              "diverged": ("x", "C3", "diverged (last completed trial)")}
    for status, (marker, color, label) in styles.items():
        pts = [(xs[e.point[0]], v) for e in rows if e.status == status
               and _positive(v := (e.final_position, e.final_velocity)[index])]
        if pts:
            ax.plot(*zip(*pts, strict=True), marker, color=color, ms=6, ls="none", label=label)
    for status, color in (("refused", "C7"), ("failed", "C1")):
        at = sorted({xs[e.point[0]] for e in rows if e.status == status})
        for i, x in enumerate(at):
            ax.axvline(x, color=color, ls="--", lw=1, label=status if i == 0 else None)
    _target_lines(ax, rows, index, what)
    ax.set_yscale("log")
    ax.set_ylabel(f"final max {what}\nerror ({_UNITS[index]})")
    ax.grid(True, which="both", alpha=0.3)
    _legend(ax)


def _reach_panel(ax: Any, rows: list[_Experiment], xs: list[float]) -> None:
    """Trials to reach the target against the axis; the done ones never reaching it on top."""
    top = max([e.planned or len(e.trial_numbers) for e in rows] + [1]) + 1
    reached = [(xs[e.point[0]], e.reach) for e in rows if e.reach is not None]
    never = [xs[e.point[0]] for e in rows if e.reach is None and e.status == "done"]
    if reached:
        ax.plot(*zip(*reached, strict=True), "o", color="C2", ms=6, ls="none",
                label="target met")
    if never:
        ax.plot(never, [top] * len(never), "v", color="C3", ms=7, ls="none",
                label="done, target never met")
    ticks = _int_ticks(top - 1)
    ax.set_yticks([*ticks, top], [str(t) for t in ticks] + ["never"])
    ax.set_ylim(0.5, top + 0.5)
    ax.set_ylabel("trials to reach\nthe target")
    ax.grid(True, alpha=0.3)
    _legend(ax)


def _axis_figure(rows: list[_Experiment], sweep: _Sweep, out: Path) -> tuple[str, str]:
    """One grid axis: final errors and trials to reach against the axis value."""
    plt = pyplot()
    key, values = next(iter(sweep.grid.items()))
    fig, axes = plt.subplots(3, 1, figsize=(8.5, 8.5), sharex=True, constrained_layout=True)
    xs = _set_axis(axes[-1], key, values)
    for index in (0, 1):
        _final_panel(axes[index], rows, xs, index)
    _reach_panel(axes[2], rows, xs)
    axes[0].set_title(_title(f"{sweep.name}: final errors and trials to reach the target "
                             f"against {key}"), fontsize=10)
    name = _save(fig, out, "axis")
    return name, (f"Final max position and velocity error (log scale) and trials to reach the "
                  f"target against {key}, one marker per experiment")


def _cells(rows: list[_Experiment], shape: tuple[int, int]) -> tuple[np.ndarray, dict]:
    """Median final position error of the done experiments per cell; members per cell."""
    members: dict[tuple[int, int], list[_Experiment]] = {}
    for e in rows:
        members.setdefault(e.point, []).append(e)
    data = np.full(shape, np.nan)
    for (i, j), group in members.items():
        done = [e.final_position for e in group
                if e.status == "done" and _positive(e.final_position)]
        if done:
            data[i, j] = float(np.median(done))
    return data, members


def _annotate(ax: Any, im: Any, data: np.ndarray, members: dict, random: bool) -> None:
    """Cell texts: the error (and how many were done), or the status of an empty cell."""
    plt = pyplot()
    small = data.size > 60
    for (i, j), value in np.ndenumerate(data):
        group = members.get((i, j), [])
        done = sum(e.status == "done" for e in group)
        if math.isfinite(value):
            r, g, b, _ = im.cmap(im.norm(math.log10(value)))
            color = "black" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "white"
            text = fmt(value) + (f"\n{fmt(done)}/{fmt(len(group))} done"
                                 if random and done < len(group) else "")
        else:
            ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="//",
                                       edgecolor="0.55", lw=0))
            statuses = Counter(e.status for e in group if e.status != "done")
            text = statuses.most_common(1)[0][0] if statuses else "not run"
            color = "black"
        if data.size <= _MAX_ANNOTATED:
            ax.text(j, i, text, ha="center", va="center", color=color,
                    fontsize=6 if small else 8)


def _heatmap_figure(rows: list[_Experiment], sweep: _Sweep, out: Path) -> tuple[str, str]:
    """Two grid axes: log10 of the final position error over axis 1 x axis 2."""
    plt = pyplot()
    (k1, v1), (k2, v2) = sweep.grid.items()
    data, members = _cells(rows, (len(v1), len(v2)))
    width, height = min(3.5 + 0.9 * len(v2), 16.0), min(2.5 + 0.55 * len(v1), 12.0)
    fig, ax = plt.subplots(figsize=(width, height), constrained_layout=True)
    cmap = plt.get_cmap("viridis").with_extremes(bad="white")
    logs = np.ma.masked_invalid(np.log10(data))
    im = ax.imshow(logs, cmap=cmap, origin="lower", aspect="auto",
                   **({} if logs.count() else {"vmin": 0.0, "vmax": 1.0}))
    if logs.count():
        fig.colorbar(im, ax=ax, label=f"log10 final max position error ({_UNITS[0]})")
    _annotate(ax, im, data, members, bool(sweep.random))
    ax.set_xticks(range(len(v2)), [_value_text(v) for v in v2],
                  rotation=30 if len(v2) > 6 else 0)
    ax.set_yticks(range(len(v1)), [_value_text(v) for v in v1])
    ax.set_xlabel(k2)
    ax.set_ylabel(k1)
    what = "median over the samples of the " if sweep.random else ""
    ax.set_title(_title(f"{sweep.name}: {what}final max position error ({_UNITS[0]}) over "
                        f"{k1} × {k2}"), fontsize=10)
    name = _save(fig, out, "heatmap")
    caption = (f"Heat map of log10 of the {what}final max position error over {k1} × {k2}; "
               f"hatched cells have no done experiment and are marked with their status")
    if data.size > _MAX_ANNOTATED:
        caption += f" (cells not annotated above {fmt(_MAX_ANNOTATED)} cells)"
    return name, caption


def _band(group: list[_Experiment]) -> tuple[np.ndarray, ...]:
    """Trials, median, low and high percentile, samples of the max position error per trial."""
    n = max((int(e.trial_numbers.max()) for e in group if len(e.trial_numbers)), default=0)
    values = np.full((len(group), n), np.nan)
    for row, e in enumerate(group):
        ok = np.isfinite(e.position) & (e.position > 0)
        values[row, e.trial_numbers[ok] - 1] = e.position[ok]
    counts = np.sum(np.isfinite(values), axis=0)
    keep = counts > 0
    values = values[:, keep]
    trials = np.arange(1, n + 1)[keep]
    if not len(trials):
        return trials, *(np.empty(0),) * 3, counts[keep]
    median = np.nanmedian(values, axis=0)
    low, high = np.nanpercentile(values, _BAND, axis=0)
    return trials, median, low, high, counts[keep]


def _band_groups(rows: list[_Experiment], sweep: _Sweep) -> list[tuple[str, list]]:
    """One group per grid point (up to :data:`MAX_BANDS`), else all samples together."""
    groups: dict[tuple[int, ...], list[_Experiment]] = {}
    for e in rows:
        groups.setdefault(e.point, []).append(e)
    if not sweep.grid or len(groups) > MAX_BANDS:
        return [("all samples", rows)]
    return [(_point_label(p, sweep), groups[p]) for p in sorted(groups)]


def _bands_figure(rows: list[_Experiment], sweep: _Sweep, out: Path) -> tuple[str, str]:
    """Random samples: the median and 5-95 % band of the max position error per trial."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(9.0, 4.8), constrained_layout=True)
    last = 1
    groups = _band_groups(rows, sweep)
    for i, (label, group) in enumerate(groups):
        trials, median, low, high, counts = _band(group)
        if not len(trials):
            continue
        last = max(last, int(trials[-1]))
        color = f"C{i % 10}"
        ax.fill_between(trials, low, high, color=color, alpha=0.2, lw=0)
        ax.plot(trials, median, "o-", color=color, ms=3, lw=1.4,
                label=f"{label}, median (n = {fmt(int(counts.max()))})")
    ax.fill_between([], [], [], color="0.5", alpha=0.2, lw=0,
                    label=f"{fmt(_BAND[0])}–{fmt(_BAND[1])} % of the samples")
    _target_lines(ax, rows, 0, "position")
    ax.set_yscale("log")
    ax.set_xticks(_int_ticks(last))
    ax.set_xlim(0.5, last + 0.5)
    ax.set_xlabel("trial")
    ax.set_ylabel(f"max position error ({_UNITS[0]})")
    ax.grid(True, which="major", alpha=0.3)
    ax.grid(True, which="minor", alpha=0.1)
    _legend(ax)
    ax.set_title(_title(f"{sweep.name}: max position error per trial over the random "
                        f"samples, median and {fmt(_BAND[0])}–{fmt(_BAND[1])} % band"),
                 fontsize=10)
    name = _save(fig, out, "bands")
    per = "one band per grid point" if len(groups) > 1 else "all samples together"
    return name, (f"Convergence bands ({per}): lines are the medians, shaded the "
                  f"{fmt(_BAND[0])}–{fmt(_BAND[1])} % bands over the samples still running at "
                  f"each trial")


def _figures(doc: Document, rows: list[_Experiment], sweep: _Sweep, out: Path) -> list[str]:
    """The figures of the plan's case, with the text saying which; their file names."""
    planned = [e for e in rows if e.point is not None]
    figures = []
    if not planned:
        doc.paragraph("No stored experiment belongs to the latest plan: no figure.")
        return []
    n_axes = len(sweep.grid)
    if n_axes == 1 and not sweep.random:
        figures.append(_axis_figure(planned, sweep, out))
    elif n_axes == 2:
        figures.append(_heatmap_figure(planned, sweep, out))
    elif n_axes > 2:
        doc.paragraph(f"The plan has {fmt(n_axes)} grid axes ({', '.join(sweep.grid)}): a heat "
                      f"map per value of the remaining axes would be too many figures, so the "
                      f"grid is reported in the table per grid point only.")
    if sweep.random:
        points = len({e.point for e in planned})
        if sweep.grid and points > MAX_BANDS:
            doc.paragraph(f"The samples were drawn at {fmt(points)} grid points, more than "
                          f"{fmt(MAX_BANDS)}: the convergence figure shows the overall band "
                          f"over all of them; the table per grid point gives each one.")
        figures.append(_bands_figure(planned, sweep, out))
    if not figures and n_axes <= 2:
        doc.paragraph("Nothing was swept: no figure, the tables only.")
    for name, caption in figures:
        doc.figure(name, caption)
    return [name for name, _ in figures]


# --------------------------------------------------------------- tables
def _median(values: list) -> float | None:
    values = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.median(values)) if values else None


def _grid_table(doc: Document, rows: list[_Experiment], sweep: _Sweep) -> None:
    """Per grid point: counts by status, the fraction converged and the median final errors."""
    groups: dict[tuple[int, ...], list[_Experiment]] = {}
    for e in rows:
        if e.point is not None:
            groups.setdefault(e.point, []).append(e)
    points = sorted(groups)                      # plan order: the first grid key slowest
    table = []
    for p in points[:MAX_ROWS]:
        group = groups[p]
        by = Counter(e.status for e in group)
        converged = sum(e.converged for e in group)
        done = [e for e in group if e.status == "done"]
        table.append([*(_value_text(v[i]) for v, i in zip(sweep.grid.values(), p, strict=True)),
                      len(group), *(by.get(s, 0) for s in STATUSES), converged,
                      _percent(converged, len(group)),
                      _median([e.final_position for e in done]),
                      _median([e.final_velocity for e in done])])
    caption = ("Per grid point: experiments by status, converged ones, and the median final "
               "errors of the done ones")
    if len(points) > MAX_ROWS:
        caption += f" (the first {fmt(MAX_ROWS)} of {fmt(len(points))} grid points)"
    doc.table([*sweep.grid, "experiments", *STATUSES, "converged", "converged %",
               f"median final position error ({_UNITS[0]})",
               f"median final velocity error ({_UNITS[1]})"], table, caption)


def _param_keys(rows: list[_Experiment], sweep: _Sweep) -> list[str]:
    keys = list(sweep.axes)
    for e in rows:
        keys += [k for k in e.params if k not in keys]
    return keys


def _sort_key(e: _Experiment) -> float:
    v = e.final_position
    return v if v is not None and not math.isnan(v) else math.inf


def _ranked_tables(doc: Document, rows: list[_Experiment], sweep: _Sweep) -> None:
    """The best and the worst done experiments by final position error."""
    done = sorted((e for e in rows if e.status == "done"), key=_sort_key)
    if not done:
        doc.paragraph("No experiment is done: no ranking.")
        return
    keys = _param_keys(done, sweep)
    header = ["experiment", *keys, f"final position error ({_UNITS[0]})",
              f"final velocity error ({_UNITS[1]})", "trials to reach", "trials"]

    def line(e: _Experiment) -> list:
        return [e.name, *(_value_text(e.params[k]) if k in e.params else "-" for k in keys),
                e.final_position, e.final_velocity, e.reach, len(e.trial_numbers)]

    if len(done) <= 2 * RANKED:
        doc.table(header, [line(e) for e in done],
                  f"The {fmt(len(done))} done experiments, best first by final position error")
        return
    doc.table(header, [line(e) for e in done[:RANKED]],
              f"The {fmt(RANKED)} best of {fmt(len(done))} done experiments (final position "
              f"error)")
    doc.table(header, [line(e) for e in reversed(done[-RANKED:])],
              f"The {fmt(RANKED)} worst of {fmt(len(done))} done experiments, worst first")


def _message(text: str | None) -> str:
    """An error message on one line, at most :data:`MESSAGE_LENGTH` characters."""
    text = " ".join(str(text or "-").split())
    return text if len(text) <= MESSAGE_LENGTH else text[:MESSAGE_LENGTH - 1] + "…"


def _failed_table(doc: Document, rows: list[_Experiment], sweep: _Sweep) -> None:
    """The diverged, refused and failed experiments with their messages."""
    bad = [e for e in rows if e.status != "done"]
    if not bad:
        doc.paragraph("No experiment diverged, was refused or failed.")
        return
    keys = _param_keys(bad, sweep)
    caption = "Diverged and failed experiments, with their messages"
    if len(bad) > MAX_ROWS:
        caption += f" (the first {fmt(MAX_ROWS)} of {fmt(len(bad))})"
    doc.table(["experiment", "status", *keys, "trials", "message"],
              [[e.name, e.status, *(_value_text(e.params[k]) if k in e.params else "-"
                                    for k in keys), len(e.trial_numbers), _message(e.error)]
               for e in bad[:MAX_ROWS]], caption)


# ----------------------------------------------------------------- entry
def write_report(store: Store, out: str | Path) -> Path:
    """Write the report of a batch: ``report.md``, ``report.html`` and PNG figures.

    The report covers the store's latest batch plan (``store.batches()[-1]``)
    and every stored experiment: a header with the plan, the counts by status
    and what was swept; the figures of the case (one grid axis: final errors
    and trials to reach against the axis; two: a heat map; random samples:
    convergence bands); the fraction converged; tables per grid point, of
    the best and worst experiments and of the diverged and failed ones.

    Parameters
    ----------
    store : Store
        The results store (read only; may be open read-only).
    out : str or Path
        Output folder (created); the report's figures of an earlier report
        that this one does not draw are removed.

    Returns
    -------
    Path
        The path of ``report.md`` (``report.html`` is beside it).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sweep = _sweep(store)
    rows = [_summarise(r, store.metrics(r["id"]), sweep) for r in store.experiments()]
    doc = Document(f"Batch report: {sweep.name}")
    _header(doc, sweep, store.counts(), rows)
    drawn: list[str] = []
    if not rows:
        doc.paragraph("No experiments are stored yet: nothing to plot or rank.")
    else:
        doc.paragraph(_definitions(rows))
        doc.heading("Figures")
        drawn = _figures(doc, rows, sweep, out)
        doc.heading("Tables")
        if sweep.grid and (sweep.random or len(sweep.grid) > 2):
            _grid_table(doc, rows, sweep)
        _ranked_tables(doc, rows, sweep)
        _failed_table(doc, rows, sweep)
    for name in set(FIGURES.values()) - set(drawn):
        (out / name).unlink(missing_ok=True)
    md, _ = doc.write(out)
    return md
