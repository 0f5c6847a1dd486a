"""The one plotting style of the project's figures.

Every figure a command writes goes through here, so that they read alike and can go
into a paper: PNG at >= 150 dpi with an SVG beside it (`save`), series told apart by
colour AND marker AND line style (`series`, and the default property cycle that
`pyplot()` installs), so curves lying on top of each other stay visible, and SI-prefixed
units with a real µ (`si_prefix`, `axis_label`, `format_si`). For a page: figures at
most `PAGE_WIDTH` wide so that their 8-9 pt text stays readable where a report shows them at
the page's width, panel letters (`letter_panels`), one key outside the data (`key_below`,
`key_in`), log axes labelled at decades (`log_ticks`); `problems(fig)` lists what breaks
these rules and `save(..., strict=True)` refuses such a figure.

    plt = plotstyle.pyplot()
    fig, ax = plt.subplots()
    k, unit = plotstyle.si_prefix(tip_y, "m")          # e.g. (1e6, "µm")
    ax.plot(t, k * tip_y, **plotstyle.series(0))
    ax.set(xlabel=plotstyle.axis_label("t", "s"), ylabel=plotstyle.axis_label("tip y", unit))
    plotstyle.save(fig, out / "tip")                     # tip.png + tip.svg

matplotlib is an optional dependency (the `plots` extra); `pyplot()` raises
`MissingExtra` naming it when it is absent.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

DPI = 150
PAGE_WIDTH = 7.5     # in: the widest figure, shown at a report's page width
MIN_FONT = 7.5       # pt: the smallest text of a figure (tick labels, keys)
# colour-blind-safe (Okabe-Ito) colours, each paired with its own marker and dash pattern
COLORS = ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000", "#F0E442"]
MARKERS = ["o", "s", "^", "D", "v", "x", "P", "*"]
LINESTYLES = ["-", "--", "-.", ":", (0, (5, 1, 1, 1)), (0, (3, 1, 1, 1, 1, 1)), (0, (1, 1)),
              (0, (8, 2))]
# open markers so that a series drawn on top of another leaves the one below visible
RC = {
    "figure.dpi": 100,
    "savefig.dpi": DPI,
    "font.size": 9,
    "axes.titlesize": 9,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.5,
    "lines.linewidth": 1.3,
    "lines.markersize": 4.5,
    "lines.markerfacecolor": "none",
    "svg.hashsalt": "catheter-vessel",   # reproducible SVG ids
    "svg.fonttype": "none",             # text stays text in the SVG
}

_PREFIXES = [(1e9, "G"), (1e6, "M"), (1e3, "k"), (1.0, ""), (1e-3, "m"), (1e-6, "µ"),
             (1e-9, "n"), (1e-12, "p")]


class MissingExtra(ImportError):
    """An optional dependency is not installed; the message names the extra to install."""

    def __init__(self, module: str, extra: str):
        super().__init__(f"{module} is not installed: pip install 'catheter-vessel[{extra}]'")
        self.module, self.extra = module, extra


def series(i: int, markevery=None) -> dict:
    """Keyword arguments for the i-th series of a plot: colour, marker and line style all
    differ from series to series (they cycle together, period 8). `markevery` thins the
    markers of dense curves (e.g. 12 markers per curve: `markevery=max(1, n // 12)`)."""
    i %= len(COLORS)
    kw = {"color": COLORS[i], "marker": MARKERS[i], "linestyle": LINESTYLES[i]}
    if markevery is not None:
        kw["markevery"] = markevery
    return kw


def pyplot():
    """matplotlib.pyplot on the Agg backend with the project's style applied."""
    try:
        import matplotlib
    except ImportError:
        raise MissingExtra("matplotlib", "plots") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from cycler import cycler

    matplotlib.rcParams.update(RC)
    matplotlib.rcParams["axes.prop_cycle"] = (cycler(color=COLORS) + cycler(marker=MARKERS)
                                              + cycler(linestyle=LINESTYLES))
    return plt


def letter_panels(axes) -> None:
    """Prefix the titles of `axes` (in order) with (a), (b), ...: the report's text refers
    to panels by letter."""
    for k, ax in enumerate(axes):
        ax.set_title(f"({chr(ord('a') + k)}) {ax.get_title()}".rstrip())


def _handles(axes) -> tuple[list, list]:
    """The distinct (handle, label) pairs of the artists of `axes`, first seen first."""
    seen, handles, labels = set(), [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in seen:
                seen.add(lab)
                handles.append(h)
                labels.append(lab)
    return handles, labels


def key_below(fig, axes, ncol: int = 4, **kw):
    """One key for the figure below its panels, out of every panel's data: the distinct
    labels of `axes`. Call before `save` (which lays the figure out around it)."""
    handles, labels = _handles(axes)
    leg = fig.legend(handles, labels, loc="outside lower center", ncol=min(ncol, len(labels)),
                     frameon=False, **kw)
    return leg


def key_in(ax, axes, **kw):
    """The key of `axes` drawn in the empty panel `ax` (which is hidden otherwise)."""
    ax.axis("off")
    handles, labels = _handles(axes)
    return ax.legend(handles, labels, loc="center", frameon=False, **kw)


def _plain_label(v, _pos=None) -> str:
    return f"{v:g}" if v > 0 else ""


def _power_label(v, _pos=None) -> str:
    """10^e, or m×10^e off the decades."""
    if v <= 0:
        return ""
    e = math.floor(math.log10(v) + 1e-9)
    m = round(v / 10 ** e, 6)
    return f"$10^{{{e}}}$" if m == 1 else f"${m:g}\\times10^{{{e}}}$"


def log_ticks(ax, axis: str = "y") -> None:
    """Label a log axis at its decades only, or at 1, 2, 5 per decade where it spans less
    than two; as plain numbers where all lie in [0.01, 1000], else all as powers of ten;
    minor ticks unlabelled. Call after the data (and limits) are set."""
    from matplotlib import ticker

    a = ax.yaxis if axis == "y" else ax.xaxis
    lo, hi = sorted(ax.get_ylim() if axis == "y" else ax.get_xlim())
    subs = (1.0,) if math.log10(hi / max(lo, 1e-300)) >= 2 else (1.0, 2.0, 5.0)
    a.set_major_locator(ticker.LogLocator(base=10, subs=subs))
    plain = lo >= 0.01 * (1 - 1e-9) and hi <= 1000
    a.set_major_formatter(ticker.FuncFormatter(_plain_label if plain else _power_label))
    a.set_minor_locator(ticker.LogLocator(base=10, subs=tuple(range(2, 10))))
    a.set_minor_formatter(ticker.NullFormatter())


def _data_points(ax, renderer=None) -> np.ndarray:
    """Display coordinates of the lines of `ax` inside its frame, with points along each
    segment (a straight line under a key has its ends outside it)."""
    box = ax.get_window_extent(renderer)
    out = []
    for line in ax.get_lines():
        if not line.get_visible() or len(line.get_xydata()) == 0:
            continue
        xy = line.get_transform().transform(np.asarray(line.get_xydata(), dtype=float))
        xy = xy[np.all(np.isfinite(xy), axis=1)]
        if len(xy) > 1:
            f = np.linspace(0, 1, 25)[:, None, None]
            xy = (xy[:-1] + f * (xy[1:] - xy[:-1])).reshape(-1, 2)
        inside = ((xy[:, 0] >= box.x0) & (xy[:, 0] <= box.x1)
                  & (xy[:, 1] >= box.y0) & (xy[:, 1] <= box.y1))
        out.append(xy[inside])
    return np.vstack(out) if out else np.zeros((0, 2))


def problems(fig) -> list[str]:
    """What keeps `fig` from a page: wider than PAGE_WIDTH, text below MIN_FONT, a key
    over plotted data (or over a panel), a panel without its letter (of several)."""
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    out = []
    width = fig.get_size_inches()[0]
    if width > PAGE_WIDTH + 1e-9:
        out.append(f"{width:.2f} in wide > {PAGE_WIDTH} in")
    panels = [ax for ax in fig.axes if ax.axison]
    for ax in panels:
        if len(panels) > 1 and not ax.get_title().startswith("("):
            out.append(f"panel without a letter: {ax.get_title()!r}")
        for t in ax.get_xticklabels() + ax.get_yticklabels():
            if t.get_text() and t.get_visible() and t.get_fontsize() < MIN_FONT - 1e-9:
                out.append(f"{ax.get_title()!r}: tick label at {t.get_fontsize():g} pt")
                break
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None] + fig.legends
    for leg in legends:
        box = leg.get_window_extent(r)
        if leg.get_texts() and leg.get_texts()[0].get_fontsize() < MIN_FONT - 1e-9:
            out.append(f"key text at {leg.get_texts()[0].get_fontsize():g} pt")
        for ax in panels:
            pts = _data_points(ax, r)
            hit = ((pts[:, 0] > box.x0) & (pts[:, 0] < box.x1)
                   & (pts[:, 1] > box.y0) & (pts[:, 1] < box.y1))
            if hit.any():
                out.append(f"key {[t.get_text() for t in leg.get_texts()][:3]} covers data "
                           f"of {ax.get_title()!r}")
            if leg in fig.legends and box.overlaps(ax.get_window_extent(r)):
                out.append(f"figure key over panel {ax.get_title()!r}")
    return out


def save(fig, path, dpi: int = DPI, close: bool = True, strict: bool = False) -> list[Path]:
    """Write `fig` as PNG (at `dpi`, at least 150) and SVG beside it: `path` with or without
    a suffix; returns [png, svg]. Metadata dates are left out so that an unchanged figure
    rewrites the same bytes. `strict`: refuse a figure with `problems`."""
    if dpi < DPI:
        raise ValueError(f"dpi {dpi} < {DPI}: figures are written at >= {DPI} dpi")
    if strict and (bad := problems(fig)):
        raise ValueError(f"{path}: " + "; ".join(bad))
    path = Path(path)
    base = path.with_suffix("") if path.suffix.lower() in (".png", ".svg") else path
    base.parent.mkdir(parents=True, exist_ok=True)
    png, svg = base.with_name(base.name + ".png"), base.with_name(base.name + ".svg")
    fig.savefig(png, dpi=dpi, metadata={"Software": None})
    fig.savefig(svg, metadata={"Date": None, "Creator": None})
    if close:
        import matplotlib.pyplot as plt
        plt.close(fig)
    return [png, svg]


def si_prefix(values, unit: str) -> tuple[float, str]:
    """(factor, prefixed unit) putting the largest finite |value| between 1 and 1000, e.g.
    si_prefix(2.5e-5, "m") == (1e6, "µm"). Multiply the data by the factor."""
    a = np.abs(np.asarray(values, dtype=float))
    a = a[np.isfinite(a) & (a > 0)]
    if a.size == 0:
        return 1.0, unit
    peak = float(a.max())
    for scale, p in _PREFIXES:
        if peak >= scale * (1 - 1e-9):
            return 1.0 / scale, p + unit
    scale, p = _PREFIXES[-1]
    return 1.0 / scale, p + unit


def axis_label(quantity: str, unit: str) -> str:
    """'quantity (unit)', or the bare quantity for a dimensionless one (unit '' or '1')."""
    return quantity if unit in ("", "1") else f"{quantity} ({unit})"


def format_si(value: float, unit: str, digits: int = 3) -> str:
    """A value with an SI prefix and `digits` significant digits: format_si(2.53e-5, 'm')
    == '25.3 µm'. nan/inf print as such."""
    if value is None or not math.isfinite(value):
        return f"{value} {unit}".strip()
    if value == 0:
        return f"0 {unit}".strip()
    if abs(value) < _PREFIXES[-1][0] or unit.startswith("kg"):
        # below the smallest prefix, or kilogram-based (prefixes go on the gram): as it is
        return f"{value:.{digits}g} {unit}".strip()
    k, u = si_prefix(value, unit)
    return f"{value * k:.{digits}g} {u}".strip()
