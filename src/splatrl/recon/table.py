"""Table 1: surface metrics of every model beside the paper's published rows.

``PAPER_TABLE1`` holds the three rows of the paper's Table 1 (Chamfer, Hausdorff-95 and Hausdorff
distance, normalized by the solar-panel span), as published; :func:`build_table1` puts this run's
metrics (:mod:`splatrl.stages.metrics` outputs) and capture/ΔV counts next to them.
"""

from __future__ import annotations

import math

import pandas as pd

from splatrl.design import METRICS, MODELS, images_label, paper_ordering, table1_models

PAPER_SOURCE = "the paper's Table 1 (Chamfer / Hausdorff-95 / Hausdorff abs., normalized by the solar-panel span)"
PAPER_TABLE1 = {n: m.paper for n, m in table1_models().items() if m.paper}
"""Row key -> (paper's row label, Chamfer, HD95, HD), each ÷ the solar-panel span (PAPER_SOURCE),
from :data:`splatrl.design.MODELS`."""

ROWS = {n: m.label for n, m in table1_models().items()}
"""Row key -> label shown in the table (``{images}``: the row's budget of images), in table order
(:data:`splatrl.design.MODELS`)."""

METRIC_COLUMNS = {n: n for n, m in METRICS.items() if m.measured}
"""Column -> key in the metrics stage's metrics.json (:data:`splatrl.design.METRICS`)."""
COLUMNS = ["row", "method", *METRIC_COLUMNS, "captures", "budget", "delta_v_mps", "paper_chamfer", "paper_hd95",
           "paper_hd"]  # fmt: skip
SHORT_MARK = "⚠"
"""Marks a row whose model had fewer images than its budget (a rollout short of it, recorded)."""
ORDER_KEYS = ("chamfer", "hd95", "hd")


def build_table1(metrics: dict[str, dict], captures: dict[str, tuple[int, float]]) -> pd.DataFrame:
    """One row per entry of :data:`ROWS` (all required), columns :data:`COLUMNS`.

    Args:
        metrics: row key -> metrics.json of its metrics stage (chamfer, hd95, hd ÷ D, ...; the
            PSNR fields may be absent, as for the ground-truth floor).
        captures: row key -> (successful captures, ΔV used [m/s]) or (captures, ΔV, budget), the
            budget being the images the row's model should have had (default: its captures);
            rows left out get None.

    The ``paper_*`` columns hold :data:`PAPER_TABLE1` where the paper has the row, else None.
    """
    missing = [k for k in ROWS if k not in metrics]
    if missing:
        raise KeyError(f"table1 needs metrics for rows {missing}")
    records = []
    for key, label in ROWS.items():
        m = metrics[key]
        for col in ("chamfer", "hd95", "hd"):
            if col not in m:
                raise KeyError(f"metrics of row {key!r} lack {col!r}")
        n, dv, *budget = captures.get(key, (None, None))
        rec = {"row": key, "method": images_label(label, budget[0] if budget else n)}
        rec.update({col: m.get(src) for col, src in METRIC_COLUMNS.items()})
        rec["captures"], rec["delta_v_mps"] = n, dv
        rec["budget"] = budget[0] if budget else n
        paper = PAPER_TABLE1.get(key)
        rec["paper_chamfer"], rec["paper_hd95"], rec["paper_hd"] = paper[1:] if paper else (None, None, None)
        records.append(rec)
    return pd.DataFrame.from_records(records, columns=COLUMNS)


def short_rows(table: pd.DataFrame) -> pd.DataFrame:
    """The rows of ``table`` whose model had fewer images than its budget."""
    n, budget = pd.to_numeric(table["captures"]), pd.to_numeric(table["budget"])
    return table[(n < budget).fillna(False)]


def shortfall_note(table: pd.DataFrame) -> str:
    """One sentence naming every row short of its budget ("" when none)."""
    short = short_rows(table)
    if short.empty:
        return ""
    parts = [f"{r.method} has {int(r.captures)} of its {int(r.budget)} images" for r in short.itertuples(index=False)]
    return (f"{SHORT_MARK} Short of the budget: " + "; ".join(parts) + ". Its rollout ended short even after the "
            "completion rule (rollout.shortfall: record); the images were not padded, and the row is not a "
            "matched-budget comparison with the others.")  # fmt: skip


def ordering_check(table: pd.DataFrame) -> tuple[bool, str]:
    """Whether the paper's ordering (:func:`splatrl.design.paper_ordering`: Splat-RL-62 <
    Splat-RL-31 < heuristic coverage) holds on Chamfer, HD95 and HD in ``table``; returns (holds, a
    one-line statement naming any failure, and saying so when one of its rows is short of its
    budget)."""
    rows = table.set_index("row")
    order = paper_ordering()
    said, listed = ([images_label(MODELS[r].paper_name[i], rows.loc[r, "budget"]) for r in order] for i in (0, 1))
    short = set(short_rows(table)["row"]) & set(order)
    caveat = (f" {SHORT_MARK} Unmatched: {', '.join(sorted(short))} had fewer images than the budget, so this "
              "is not the paper's matched comparison.") if short else ""  # fmt: skip
    failed = []
    for k in ORDER_KEYS:
        vals = [float(rows.loc[r, k]) for r in order]
        if not all(a < b for a, b in zip(vals, vals[1:])):
            failed.append(f"{k} ({' / '.join(f'{v:.4f}' for v in vals)})")
    stated = " < ".join(said)
    if not failed:
        return True, (f"The paper's ordering ({stated} on Chamfer, HD95 and HD) holds in this run." + caveat)
    return False, (f"The paper's ordering ({stated}) does not hold in this run on " + ", ".join(failed)
                   + f" ({' / '.join(listed)})." + caveat)  # fmt: skip


def _fmt(v, digits: int) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if isinstance(v, (int,)) and not isinstance(v, bool):
        return str(v)
    return f"{float(v):.{digits}f}"


def table1_markdown(table: pd.DataFrame, note: str) -> str:
    """Markdown of :func:`build_table1`'s table, the paper's rows as columns beside it, ``note`` below."""
    measured = [m for m in METRICS.values() if m.measured]
    dv = METRICS["delta_v_mps"]
    head = ["Method", *(m.header for m in measured), "Captures", dv.header,
            *(f"Paper {METRICS[k].header}" for k in ORDER_KEYS)]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in table.itertuples(index=False):
        short = r.captures is not None and r.budget is not None and pd.notna(r.captures) and r.captures < r.budget
        caps = f"{int(r.captures)} of {int(r.budget)} {SHORT_MARK}" if short else _fmt(r.captures, 0)
        row = r._asdict()
        cells = [f"{r.method} {SHORT_MARK}" if short else r.method, *(_fmt(row[m.name], m.digits) for m in measured),
                 caps, _fmt(r.delta_v_mps, dv.digits), *(_fmt(row[f"paper_{k}"], METRICS[k].digits) for k in ORDER_KEYS)]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    legend = ("Distances ÷ the characteristic span D (this run) or the solar-panel span (paper columns, "
              "from the paper's Table 1); wing = the withheld +wing; F-score and wing completeness at the metrics "
              "threshold; PSNR on the held-out lit evaluation views inside / outside the withheld cone.")  # fmt: skip
    shortfall = shortfall_note(table)
    return "\n".join(lines) + "\n\n" + legend + "\n\n" + (shortfall + "\n\n" if shortfall else "") + note + "\n"
