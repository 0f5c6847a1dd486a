"""The one plotting style of the project's figures.

Every figure a command writes goes through here, so that they read alike and can go
into a paper: PNG at >= 150 dpi with an SVG beside it (`save`), series told apart by
colour AND marker AND line style (`series`, and the default property cycle that
`pyplot()` installs), so curves lying on top of each other stay visible, and SI-prefixed
units with a real µ (`si_prefix`, `axis_label`, `format_si`).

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
    "legend.fontsize": 7.5,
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


def save(fig, path, dpi: int = DPI, close: bool = True) -> list[Path]:
    """Write `fig` as PNG (at `dpi`, at least 150) and SVG beside it: `path` with or without
    a suffix; returns [png, svg]. Metadata dates are left out so that an unchanged figure
    rewrites the same bytes."""
    if dpi < DPI:
        raise ValueError(f"dpi {dpi} < {DPI}: figures are written at >= {DPI} dpi")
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
