"""Plain-text tables of one tracker's result, with the columns of the paper's Tables I and II."""

from __future__ import annotations

from typing import Any

from sttrack.metrics.clear import SPEED_BINS


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100.0 * value:.1f}"


def _err(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def _grid(header: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    lines = ["  ".join(h.ljust(w) if i == 0 else h.rjust(w) for i, (h, w) in
                       enumerate(zip(header, widths, strict=True)))]
    lines.append("  ".join("-" * w for w in widths))
    for r in rows:
        lines.append("  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in
                               enumerate(zip(r, widths, strict=True))))
    return "\n".join(lines)


def format_tables(result: Any) -> str:
    """The paper's Table I and Table II columns of one result, per class.

    Table I: S-MOTA, MOTA, FP, Miss, Mismatch (in %, plus IDF1, HOTA and the cutoffs); Table II:
    MOTP_velocity and MOTP_acceleration static/slow/fast/all with the large-error counts.

    Args:
        result: an :class:`~sttrack.metrics.evaluate.EvalResult`.

    Returns:
        The two tables (and IDF1/HOTA), as text.
    """
    classes = result.to_json()["classes"]
    level = result.level
    t1 = [[name, _pct(m["s_mota"]), _pct(m["mota"]), _pct(m["fp"]), _pct(m["miss"]),
           _pct(m["mismatch"]), _pct(m["idf1"]), _pct(m["hota"]), f"{m['score_cutoff']:.2f}",
           f"{m['s_mota_score_cutoff']:.2f}", str(m["num_objects_gt"])]
          for name, m in classes.items()]
    head1 = ["class", "S-MOTA", "MOTA", "FP", "Miss", "Mismatch", "IDF1", "HOTA", "cutoff",
             "S-cutoff", "num_gt"]
    t2 = []
    for name, m in classes.items():
        row = [name]
        for state in ("velocity", "acceleration"):
            s = m["motp_s"][state]
            row += [_err(s[b]) for b in (*SPEED_BINS, "all")] + [str(s["num_large_errors"])]
        t2.append(row)
    head2 = ["class"] + [f"{p}_{b}" for p in ("vel", "acc") for b in (*SPEED_BINS, "all", "large")]
    if not classes:
        return f"LEVEL_{level}: no ground truth of an evaluated class\n"
    return (f"Table I (LEVEL_{level}, %; best-MOTA score cutoff)\n{_grid(head1, t1)}\n\n"
            f"Table II (MOTP_S, m/s and m/s^2 at MOTA's cutoff; large = errors > alpha)\n"
            f"{_grid(head2, t2)}\n")
