"""The paper's Table I (association metrics) and Table II (MOTP_S of velocity and acceleration).

Both tables are built from evaluation results exactly as ``sttrack eval --json`` writes them
(DESIGN §4): ``{tracker name: {"level": L, "classes": {"vehicle": {...}, ...}}}``, fractions in
the JSON. Table I shows S-MOTA, MOTA, FP, Miss and Mismatch in percent per class side by side, one
row per tracker (paper Table I); Table II shows MOTP_velocity and MOTP_acceleration by the gt's
speed bin (static / slow / fast / all) with the large-error counts ``|MOTP|``, one row per
tracker and class (paper Table II). The best value of each column is bold (Markdown) or starred
(text) when there are several trackers. Missing classes or values print as ``-``.

These functions only format: no metric is computed here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, Literal

from sttrack.errors import InputError
from sttrack.types import TRACKED_TYPES

Format = Literal["markdown", "text"]

CLASS_KEYS: tuple[str, ...] = tuple(t.key for t in TRACKED_TYPES)
"""Class keys of the eval JSON, in table order (vehicle, pedestrian, cyclist)."""

CLASS_TITLES = {"vehicle": "Vehicle", "pedestrian": "Pedestrian", "cyclist": "Cyclist"}

# (JSON key, column title, higher is better, decimals) of Table I; values are fractions -> %.
TABLE_I_COLUMNS: tuple[tuple[str, str, bool, int], ...] = (
    ("s_mota", "S-MOTA↑", True, 1),
    ("mota", "MOTA↑", True, 1),
    ("fp", "FP↓", False, 1),
    ("miss", "Miss↓", False, 1),
    ("mismatch", "Mismatch↓", False, 2),
)
SPEED_BINS: tuple[str, ...] = ("static", "slow", "fast", "all")


def present_classes(results: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """Class keys that any tracker's results hold, in table order.

    Vehicle and pedestrian are always shown (the paper's two classes); cyclist when present.
    """
    seen = {c for name, r in results.items() for c in _classes(r, name)}
    return [c for c in CLASS_KEYS if c in seen or c in ("vehicle", "pedestrian")]


def _classes(result: Mapping[str, Any], tracker: str) -> Mapping[str, Any]:
    if not isinstance(result, Mapping) or not isinstance(result.get("classes"), Mapping):
        raise InputError(f"results of tracker {tracker!r} have no 'classes' mapping (expected the "
                         "JSON written by `sttrack eval --json`)")
    return result["classes"]  # type: ignore[no-any-return]


def metric_value(result: Mapping[str, Any], tracker: str, cls: str, *keys: str) -> float | None:
    """A number from the results, None where the class is absent or the value null/NaN."""
    node: Any = _classes(result, tracker).get(cls)
    if node is None:
        return None
    for i, key in enumerate(keys):
        if not isinstance(node, Mapping) or key not in node:
            where = ".".join(("classes", cls, *keys[:i + 1]))
            raise InputError(f"results of tracker {tracker!r} miss key {where!r}")
        node = node[key]
    if node is None:
        return None
    if isinstance(node, bool) or not isinstance(node, (int, float)):
        raise InputError(f"results of tracker {tracker!r}: {'.'.join(keys)} of {cls} is not a "
                         f"number: {node!r}")
    return None if math.isnan(node) else float(node)


def fmt_number(value: float | None, decimals: int) -> str:
    """A table cell: the number with ``decimals`` decimals (an integer for 0), ``-`` if unknown."""
    if value is None:
        return "-"
    return f"{value:.{decimals}f}" if decimals else f"{int(round(value))}"


def best_rows(values: Sequence[float | None], higher_is_better: bool) -> set[int]:
    """Rows holding the best value of a column (ties all marked); none if < 2 values or all tie."""
    known = [(v, i) for i, v in enumerate(values) if v is not None]
    if len(known) < 2:
        return set()
    best = max(v for v, _ in known) if higher_is_better else min(v for v, _ in known)
    if all(v == best for v, _ in known):
        return set()  # everyone ties: marking all would say nothing
    return {i for v, i in known if v == best}


def render_table(header_groups: Sequence[tuple[str, int]], headers: Sequence[str],
                 rows: Sequence[Sequence[str]], best: Sequence[set[int]], fmt: Format,
                 n_label_columns: int) -> str:
    """Renders cells as a Markdown table or aligned plain text.

    Args:
        header_groups: (title, number of columns it spans) over the value columns, text only.
        headers: one title per column.
        rows: the cells, already formatted.
        best: per column, the rows whose cell is the column's best.
        fmt: "markdown" or "text".
        n_label_columns: how many leading columns are labels (left-aligned).
    """
    marked = [
        [(f"**{c}**" if fmt == "markdown" else f"{c}*") if r in best[j] else c
         for j, c in enumerate(row)]
        for r, row in enumerate(rows)
    ]
    if fmt == "markdown":
        align = [":---" if j < n_label_columns else "---:" for j in range(len(headers))]
        lines = ["| " + " | ".join(headers) + " |", "|" + "|".join(align) + "|"]
        lines += ["| " + " | ".join(row) + " |" for row in marked]
        return "\n".join(lines) + "\n"
    if fmt != "text":
        raise ValueError(f"fmt must be 'markdown' or 'text', not {fmt!r}")
    widths = [max(len(headers[j]), *(len(row[j]) for row in marked)) for j in range(len(headers))]

    def line(cells: Sequence[str]) -> str:
        return "  ".join(c.ljust(widths[j]) if j < n_label_columns else c.rjust(widths[j])
                         for j, c in enumerate(cells)).rstrip()

    out = []
    if header_groups:
        group_cells = [" " * widths[j] for j in range(n_label_columns)]
        j = n_label_columns
        for title, span in header_groups:
            width = sum(widths[j:j + span]) + 2 * (span - 1)
            group_cells.append(title.center(width, "-") if title else " " * width)
            j += span
        out.append("  ".join(group_cells).rstrip())
    out.append(line(headers))
    out.append("  ".join("-" * w for w in widths))
    out += [line(row) for row in marked]
    return "\n".join(out) + "\n"


def table_i(results: Mapping[str, Mapping[str, Any]], fmt: Format = "markdown",
            classes: Sequence[str] | None = None) -> str:
    """The paper's Table I: association metrics in percent, classes side by side.

    Args:
        results: tracker name -> eval JSON dict (DESIGN §4), rows in this order.
        fmt: ``"markdown"`` or ``"text"`` (aligned, for the terminal).
        classes: class keys to show (default: vehicle, pedestrian, and cyclist if present).

    Returns:
        The table, newline-terminated.
    """
    classes = list(classes) if classes is not None else present_classes(results)
    multi = len(classes) > 1
    headers = ["Tracker"]
    for cls in classes:
        prefix = f"{CLASS_TITLES.get(cls, cls)} " if fmt == "markdown" and multi else ""
        headers += [f"{prefix}{title}" for _, title, _, _ in TABLE_I_COLUMNS]
    rows: list[list[str]] = []
    columns: list[list[float | None]] = []
    for cls in classes:
        for key, _, _, _ in TABLE_I_COLUMNS:
            columns.append([None if (v := metric_value(r, name, cls, key)) is None else 100.0 * v
                            for name, r in results.items()])
    decimals = [d for _ in classes for _, _, _, d in TABLE_I_COLUMNS]
    higher = [h for _ in classes for _, _, h, _ in TABLE_I_COLUMNS]
    for i, name in enumerate(results):
        rows.append([name] + [fmt_number(col[i], d) for col, d in zip(columns, decimals,
                                                                         strict=True)])
    best: list[set[int]] = [set()] + [best_rows([round_shown(v, d) for v in col], h)
                      for col, d, h in zip(columns, decimals, higher, strict=True)]
    groups = [(f" {CLASS_TITLES.get(c, c)} (%) ", len(TABLE_I_COLUMNS)) for c in classes]
    return render_table(groups, headers, rows, best, fmt, n_label_columns=1)


def round_shown(value: float | None, decimals: int) -> float | None:
    """Rounds as displayed, so that ties in the printed numbers are all marked best."""
    return None if value is None else round(value, decimals)


def table_ii(results: Mapping[str, Mapping[str, Any]], fmt: Format = "markdown",
             classes: Sequence[str] | None = None) -> str:
    """The paper's Table II: MOTP_velocity and MOTP_acceleration by speed bin, per class.

    Rows are tracker × class (grouped by class, trackers in ``results`` order); columns are
    static / slow / fast / all mean L2 errors (m/s, m/s²) and the large-error count ``|MOTP|``,
    for velocity then acceleration. Best values are marked within each class.

    Args:
        results: tracker name -> eval JSON dict (DESIGN §4).
        fmt: ``"markdown"`` or ``"text"``.
        classes: class keys to show (default: vehicle, pedestrian, and cyclist if present).

    Returns:
        The table, newline-terminated.
    """
    classes = list(classes) if classes is not None else present_classes(results)
    states = (("velocity", "MOTP_vel", "m/s"), ("acceleration", "MOTP_acc", "m/s²"))
    headers = ["Tracker", "Class"]
    groups = []
    for _, short, unit in states:
        headers += [f"{short} {b}↓" if fmt == "markdown" else f"{b}↓" for b in SPEED_BINS]
        headers.append(f"\\|{short}\\|↓" if fmt == "markdown" else f"|{short}|↓")
        groups += [(f" {short} ({unit}) ", len(SPEED_BINS)), ("", 1)]
    keys = [(state, b, 3) for state, _, _ in states for b in (*SPEED_BINS, "num_large_errors")]
    rows: list[list[str]] = []
    best: list[set[int]] = [set() for _ in headers]
    for cls in classes:
        block = []
        for name, r in results.items():
            block.append([metric_value(r, name, cls, "motp_s", state, b) for state, b, _ in keys])
        start = len(rows)
        for (name, _), values in zip(results.items(), block, strict=True):
            rows.append([name, CLASS_TITLES.get(cls, cls)] + [
                fmt_number(v, 0 if b == "num_large_errors" else d)
                for v, (_, b, d) in zip(values, keys, strict=True)])
        for j, (_, b, d) in enumerate(keys):
            decimals = 0 if b == "num_large_errors" else d
            col = [round_shown(values[j], decimals) for values in block]
            best[2 + j] |= {start + i for i in best_rows(col, higher_is_better=False)}
    return render_table(groups, headers, rows, best, fmt, n_label_columns=2)
