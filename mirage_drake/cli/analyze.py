"""``mirage analyze DIR|TABLE.csv [--out REPORT_DIR]``: the paper's statistics of a study table."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``mirage analyze``."""
    parser.add_argument("table", type=Path,
                        help="a study directory (its study.csv) or a tidy CSV table, one row "
                             "per participant x condition")
    parser.add_argument("--out", type=Path,
                        help="report directory (default: DIR/report, or TABLE_report next to "
                             "the CSV)")
    parser.add_argument("--alpha", type=float, default=0.05, help="significance level")


def default_out(table: Path) -> Path:
    """Where the report goes when --out is not given."""
    return table / "report" if table.is_dir() else table.with_name(f"{table.stem}_report")


def run(args: argparse.Namespace) -> int:
    """Analyse the table, write the report, print a short summary; 0 on success."""
    from mirage_drake.study.report import format_effect, stars, write_report
    from mirage_drake.study.statistics import analyze_table, load_table

    table = load_table(args.table)
    results = analyze_table(table, alpha=args.alpha)
    out = args.out if args.out is not None else default_out(args.table)
    report = write_report(results.table, results, out)
    n = results.table["participant"].nunique()
    print(f"{n} participants, {len(results.metrics)} metrics"
          + (f" (scored: {', '.join(results.scored_columns)})" if results.scored_columns else ""))
    significant = results.statistics[results.statistics["significant"]]
    for row in significant.to_dict("records"):
        print(f"  {row['metric']:<24} {row['effect']:<9} {format_effect(row)} {stars(row['p'])}"
              f"  [{row['test']}]")
    if significant.empty:
        print("  no significant effect")
    for metric, dropped in results.dropped.items():
        print(f"  {metric}: {len(dropped)} participant(s) dropped for missing values")
    print(f"report: {report}")
    return 0
