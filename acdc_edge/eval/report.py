"""The evaluation report in the paper's Table 1 layout: Markdown, CSV and JSON.

Columns: on the whole image Rel, RMSE, delta1-3 and %val; Rel and RMSE on the pixels
WITH initial (sensor) depth and on those WITHOUT it; milliseconds per frame. Beside the
table, every image's metrics (per_image.csv, results.json).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

from acdc_edge.eval.metrics import METRIC_NAMES, SPLITS
from acdc_edge.jsonsafe import json_safe

# (header, split, metric, scale, decimals)
TABLE1 = (
    ("Rel", "all", "abs_rel", 1.0, 3),
    ("RMSE [m]", "all", "rmse", 1.0, 3),
    ("δ1", "all", "delta1", 1.0, 3),
    ("δ2", "all", "delta2", 1.0, 3),
    ("δ3", "all", "delta3", 1.0, 3),
    ("%val", "all", "completeness", 100.0, 1),
    ("Rel w/ init", "with_initial", "abs_rel", 1.0, 3),
    ("RMSE w/ init", "with_initial", "rmse", 1.0, 3),
    ("Rel w/o init", "without_initial", "abs_rel", 1.0, 3),
    ("RMSE w/o init", "without_initial", "rmse", 1.0, 3),
)


def table_rows(methods: dict[str, dict[str, Any]]) -> list[dict[str, float | str]]:
    """One row per method: {"method", each TABLE1 header: value, "ms": median}."""
    rows = []
    for name, res in methods.items():
        row: dict[str, float | str] = {"method": name}
        for header, split, metric, scale, _ in TABLE1:
            value = res["metrics"].get(split, {}).get(metric, math.nan)
            row[header] = value * scale
        row["ms"] = res["ms"]
        rows.append(row)
    return rows


def _cell(value: float, decimals: int) -> str:
    return "–" if not math.isfinite(value) else f"{value:.{decimals}f}"


def markdown_table(report: dict[str, Any], title: str | None = None) -> str:
    """The Table 1 layout as a Markdown table (a '–' where a method has no value)."""
    heads = ["Method", *(h for h, *_ in TABLE1), "ms/frame"]
    lines = []
    if title:
        lines += [f"**{title}**", ""]
    lines += ["| " + " | ".join(heads) + " |",
              "|" + "|".join([":--", *["--:"] * (len(heads) - 1)]) + "|"]
    for row in table_rows(report["methods"]):
        cells = [str(row["method"])]
        cells += [_cell(float(row[h]), d) for h, _, _, _, d in TABLE1]
        cells.append(_cell(float(row["ms"]), 1))
        lines.append("| " + " | ".join(cells) + " |")
    skipped = report.get("skipped_no_gt", 0)
    note = f"{report['frames']} active frames of {report['data']}"
    if not str(report["data"]).startswith("replay:"):
        note += f" (split {report['split']})" if report.get("split") else " (all sequences)"
    if skipped:
        note += f"; {skipped} frames without ground truth skipped"
    lines += ["", note + ". Rel, RMSE, δ as the official code; %val = share of GT pixels "
              "with a prediction; w/ and w/o init = pixels with and without sensor depth."]
    if report.get("note"):
        lines += ["", f"**{report['note']}.**"]
    lines += quality_lines(report["methods"])
    return "\n".join(lines) + "\n"


def quality_lines(methods: dict[str, dict[str, Any]]) -> list[str]:
    """The band's row agreement and the confidence split (acdc_edge.eval.quality), a
    line per method that has them."""
    band = [f"{name} {res['band_streaks']['ratio']:.2f}x" for name, res in methods.items()
            if (res.get("band_streaks") or {}).get("ratio") is not None
            and math.isfinite(res["band_streaks"]["ratio"])]
    truth = [res["band_streaks"]["truth_ratio"] for res in methods.values()
             if (res.get("band_streaks") or {}).get("truth_ratio") is not None]
    lines = []
    if band:
        reference = (f"; the ground truth in the same pixels {truth[0]:.2f}x"
                     if truth and math.isfinite(truth[0]) else "")
        lines += ["", "Band streaks (row-to-row log-depth steps of the fill in the stereo "
                  "band over the sensor's own beside it; 1 = as smooth as measured depth"
                  f"{reference}): " + ", ".join(band) + "."]
    for name, res in methods.items():
        split = res.get("confidence_split")
        if split:
            lines += ["", f"Confidence of {name}: in the holes the more confident half has "
                      f"abs_rel {split['high']:.4f}, the less confident half "
                      f"{split['low']:.4f} ({split['ratio']:.2f}x)."]
    return lines


def write_csv_table(path: Path, report: dict[str, Any]) -> None:
    rows = table_rows(report["methods"])
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def write_per_image_csv(path: Path, report: dict[str, Any]) -> None:
    """One row per (method, image): every metric of every pixel split."""
    fields = ["method", "sequence", "timestamp_ns"] + [
        f"{s}.{m}" for s in SPLITS for m in METRIC_NAMES]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(fields)
        for name, res in report["methods"].items():
            for img in res["per_image"]:
                values = [img.get(s, {}).get(m, math.nan) for s in SPLITS for m in METRIC_NAMES]
                w.writerow([name, img["sequence"], img["timestamp_ns"], *values])


def write_report(report: dict[str, Any], out_dir: str | Path,
                 title: str | None = None) -> dict[str, Path]:
    """Write table.md, table.csv, per_image.csv and results.json into ``out_dir``."""
    from acdc_edge.data.writer import ensure_writable_dir

    out = ensure_writable_dir(Path(out_dir), "report folder")
    paths = {"markdown": out / "table.md", "csv": out / "table.csv",
             "per_image": out / "per_image.csv", "json": out / "results.json"}
    paths["markdown"].write_text(markdown_table(report, title))
    write_csv_table(paths["csv"], report)
    write_per_image_csv(paths["per_image"], report)
    paths["json"].write_text(json.dumps(json_safe(report), indent=1) + "\n")
    return paths


