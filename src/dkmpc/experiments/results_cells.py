"""Cells and rows of docs/RESULTS.md: one number format per quantity, the best of a row in bold.

A ranked row (:func:`ranked_row`) compares the columns of one quantity; the best (by the number as
printed, so that equal cells rank equal) is bold and named in the row's last cell. Where the best is a
baseline and not one of ours (:func:`ours`), the row is entered in :class:`Shortfalls`, which the page
lists at its end: a baseline that wins is shown, never hidden.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

DASH = "–"
#: Readable labels beside the names the JSON has.
LABELS = {
    "dkmpc": "DK-MPC",
    "dkmpc_shipped": "DK-MPC, shipped model",
    "dkmpc_c": "DK-MPC exported C",
    "dkmpc_c_ctypes": "C via ctypes",
    "dkmpc_flown": "DK-MPC as flown",
    "dkmpc_baseline": "DK-MPC, step-time settings off",
    "nmpc_fast": "NMPC-RTI",
    "nmpc_ipopt": "NMPC-IPOPT",
    "se3": "SE3",
    "deep_koopman": "deep Koopman",
    "dmdc": "DMDc, 12-state",
    "edmd": "EDMDc, 12-state",
    "nominal": "nominal physics",
    "dmdc16": "DMDc, 16-state",
    "edmd16": "EDMDc, 16-state",
}


def ours(name: str) -> bool:
    """Whether ``name`` is one of this project's (DK-MPC in any form, the deep Koopman model)."""
    return name.startswith("dkmpc") or name == "deep_koopman"


def head(name: str, labels: dict[str, str] | None = None) -> str:
    """A column's heading: the JSON's name, its label beside."""
    label = (labels or {}).get(name) or LABELS.get(name)
    return f"`{name}` ({label})" if label else f"`{name}`"


def num(v, digits: int = 2) -> str:
    """``v`` with ``digits`` decimals (``–`` for none, yes / no for a truth value; never ``-0.00``)."""
    if v is None:
        return DASH
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, str):
        return v
    text = f"{float(v):.{digits}f}"
    return text[1:] if text.startswith("-") and float(text) == 0 else text


def us(v) -> str:
    """A time in µs: one decimal under 100 µs, none above."""
    return DASH if v is None else num(v, 1 if abs(float(v)) < 100 else 0)


def ratio(v) -> str:
    """A ratio: ``5.3x``, ``215x``."""
    return DASH if v is None else f"{num(v, 1 if abs(float(v)) < 10 else 0)}x"


def sci(v) -> str:
    """A small error: ``2.1e-05``."""
    return DASH if v is None else f"{float(v):.1e}"


def triple(r: dict | None, keys: Sequence[str] = ("median_us", "p99_us", "max_us")) -> str:
    """``median / p99 / max`` [µs] of a timing row (``–`` for a missing one)."""
    if r is None or any(r.get(k) is None for k in keys):
        return DASH
    return " / ".join(us(r[k]) for k in keys)


def table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    """A Markdown table."""
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return out + ["| " + " | ".join(r) + " |" for r in rows]


def _key(text: str) -> float | None:
    """The number a cell prints (what the ranking compares)."""
    text = text.replace("**", "").rstrip("x")
    if text == "yes":
        return 1.0
    if text == "no":
        return 0.0
    try:
        return float(text.split(" ")[0])
    except ValueError:
        return None


@dataclass
class Shortfalls:
    """Where a baseline is ahead of every one of ours, a crash of ours, a goal not met: the page's last list."""

    items: list[tuple[str, str]] = field(default_factory=list)

    def add(self, section: str, text: str) -> None:
        self.items.append((section, text))


def ranked_row(
    lead: Sequence[str],
    cols: Sequence[str],
    values: Mapping[str, object],
    better: str | None,
    fmt: Callable[[object], str] = num,
    *,
    texts: Mapping[str, str] | None = None,
    skip: Sequence[str] = (),
    shortfalls: Shortfalls | None = None,
    where: tuple[str, str] = ("", ""),
) -> list[str]:
    """One row: ``lead`` cells, one cell per column (``fmt`` of its value, or ``texts``), the best's names.

    Args:
        values: per column, the value ranked (``None``: no run).
        better: ``"low"`` or ``"high"``; ``None``: not ranked (the last cell is ``–``).
        texts: per column, the cell to print instead of ``fmt`` of the value (ranked by the value).
        skip: columns not ranked (a crashed run), marked ``(crashed)``.
        shortfalls: where to enter the row when a baseline is best; ``where`` = (section, row name).
    """
    printed = {c: fmt(values.get(c)) for c in cols}
    keys = {c: _key(printed[c]) for c in cols if c not in skip and values.get(c) is not None}
    keys = {c: k for c, k in keys.items() if k is not None}
    best: list[str] = []
    if better in ("low", "high") and len(keys) >= 2:
        target = min(keys.values()) if better == "low" else max(keys.values())
        best = [c for c in cols if keys.get(c) == target]
        if len(best) == len(keys):
            best = []  # all equal: no best
    cells = []
    for c in cols:
        cell = (texts or {}).get(c, printed[c])
        if c in skip and values.get(c) is not None:
            cell += " (crashed)"
        cells.append(f"**{cell}**" if c in best else cell)
    if better is None:
        last = DASH
    elif best:
        last = ", ".join(f"`{c}`" for c in best)
    else:
        last = "tie" if len(keys) >= 2 else DASH
    mine = [c for c in keys if ours(c)]
    if shortfalls is not None and best and mine and not any(ours(c) for c in best):
        lead_text = ", ".join(f"`{c}` {printed[c]}" for c in best)
        rest = ", ".join(f"`{c}` {printed[c]}" for c in mine)
        shortfalls.add(where[0], f"{where[1]}: {lead_text} against {rest}")
    return [*lead, *cells, last]
