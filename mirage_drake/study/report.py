"""The report of ``mirage analyze``: markdown, tidy CSV, box plots, in the paper's format."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from mirage_drake.operator_model.mechanics import MECHANICS_METRICS
from mirage_drake.study.paper_results import PAPER_EFFECTS, paper_effect
from mirage_drake.study.statistics import CONDITIONS, EFFECTS, SPHERICITY_NOTE, StudyResults

EFFECT_NAMES = {"va": "VA", "mmipn": "MMIPN", "va:mmipn": "VA × MMIPN"}
REPORT = "report.md"
STATISTICS = "statistics.csv"
POSTHOC = "posthoc.csv"
BOXPLOTS = "boxplots.png"
SCORED_TABLE = "scored_table.csv"


def _PooledSuccessRates(table: pd.DataFrame) -> str:
    """The other reading of the success rate: all successes over all attempts, per condition
    (the table's success_rate is each participant's, averaged)."""
    cells = []
    for condition in CONDITIONS:
        rows = table[table["condition"] == condition]
        attempts = rows["attempts"].sum()
        if len(rows) and attempts > 0:
            cells.append(f"{condition} {rows['successes'].sum() / attempts:.3f} "
                         f"({int(rows['successes'].sum())} of {int(attempts)})")
    return ("Success rate pooled over participants (all successes over all attempts): "
            + ", ".join(cells) + ".")


def format_p(p: float) -> str:
    """APA style: ``p = .003``, ``p < .001``."""
    if p is None or not np.isfinite(p):
        return "p = n/a"
    if p < 0.001:
        return "p < .001"
    return "p = " + f"{p:.3f}".lstrip("0")


def _decimal(x: float, digits: int = 3) -> str:
    text = f"{x:.{digits}f}"
    return text.replace("0.", ".", 1) if abs(x) < 1 else text


def stars(p: float) -> str:
    """The paper's figure marks: * p < .05, ** p < .01, *** p < .001."""
    if p is None or not np.isfinite(p):
        return ""
    return "***" if p < 0.001 else "**" if p < 0.01 else "*" if p < 0.05 else ""


def format_effect(row) -> str:
    """One effect as the paper writes it: ``F(1,15) = 12.31, p = .003, η² = .151``."""
    if not np.isfinite(row["F"]):
        return "n/a"
    return (f"F({int(row['df1'])},{int(row['df2'])}) = {_decimal(row['F'], 2)}, "
            f"{format_p(row['p'])}, "
            f"η² = {_decimal(row['eta2'])}")


def _direction(table: pd.DataFrame, metric: str, factor: str) -> int:
    """+1 when the factor on raises the metric's mean (participants with all cells), else -1."""
    complete = table.groupby("participant")[metric].transform(lambda s: s.notna().all())
    data = table[complete.astype(bool)]
    diff = data.loc[data[factor] == 1, metric].mean() - data.loc[data[factor] == 0, metric].mean()
    return 0 if not np.isfinite(diff) or diff == 0 else int(np.sign(diff))


def _arrow(direction: int | None) -> str:
    return {1: "↑", -1: "↓", 0: "="}.get(direction, "")


def _paper_text(paper) -> str:
    p_text = (f"p {paper.p_bound[0]} {paper.p_bound[1:]}" if paper.p_bound else
              "p = " + f"{paper.p:g}".lstrip("0") if paper.p is not None else "")
    f_text = f"F = {paper.F:g}, " if paper.F is not None else ""
    return (("significant " + _arrow(paper.direction) + " ") if paper.significant
            else "n.s. ") + f"({f_text}{p_text})"


def comparison_with_paper(table: pd.DataFrame, results: StudyResults) -> pd.DataFrame:
    """Metric by metric, the paper's VA / MMIPN / interaction effects next to this study's."""
    stats = results.statistics.set_index(["metric", "effect"])
    rows = []
    for metric in results.metrics:
        for effect in EFFECTS:
            paper = paper_effect(metric, effect)
            if paper is None or (metric, effect) not in stats.index:
                continue
            row = {"metric": metric, "effect": effect, "paper": _paper_text(paper)}
            here = stats.loc[(metric, effect)]
            if here["test"] == "not analysed" or not np.isfinite(here["p"]):
                rows.append({**row, "this study": f"not analysed ({here['note']})",
                             "agree": "n/a"})
                continue
            direction = _direction(table, metric, effect) if effect in ("va", "mmipn") else None
            if paper.significant and here["significant"]:
                agree = paper.direction is None or direction is None or (
                    paper.direction == direction)
            else:
                agree = paper.significant == bool(here["significant"])
            arrow = _arrow(direction) + " " if here["significant"] and direction else ""
            rows.append({**row, "this study": ("significant " if here["significant"] else "n.s. ")
                         + arrow + f"({format_p(here['p'])})", "agree": "yes" if agree else "no"})
    return pd.DataFrame(rows, columns=["metric", "effect", "paper", "this study", "agree"])


def _md_table(frame: pd.DataFrame) -> str:
    header = "| " + " | ".join(str(c) for c in frame.columns) + " |"
    rule = "|" + "|".join("---" for _ in frame.columns) + "|"
    body = ["| " + " | ".join(str(v) for v in row) + " |" for row in frame.itertuples(False)]
    return "\n".join([header, rule, *body])


def _descriptives(table: pd.DataFrame, metrics: list[str]) -> pd.DataFrame:
    rows = []
    for metric in metrics:
        row = {"metric": metric}
        for condition in CONDITIONS:
            v = table.loc[table["condition"] == condition, metric].dropna()
            row[condition] = f"{v.mean():.3g} ± {v.std(ddof=1):.2g}" if len(v) > 1 else "n/a"
        rows.append(row)
    return pd.DataFrame(rows)


# Per-participant counts of blocks (0 or 1 with one block per condition): a box of 0/1 values
# shows nothing, so these are drawn as the mean with its 95% confidence interval.
COUNT_METRICS = ("perfect_blocks", "bad_blocks")


def mean_confidence_interval(values: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """The mean and the half-width of its ``level`` confidence interval (Student's t; 0 for
    fewer than two values)."""
    # Lazy: SciPy loads only for this computation.
    from scipy import stats

    values = np.asarray(values, dtype=float)
    mean = float(values.mean()) if len(values) else float("nan")
    if len(values) < 2:
        return mean, 0.0
    sem = float(values.std(ddof=1)) / math.sqrt(len(values))
    return mean, sem * float(stats.t.ppf(0.5 + level / 2, len(values) - 1))


def _DrawCounts(ax, data, colors) -> None:
    """Bars of the per-condition means with 95% confidence intervals, and the points."""
    rng = np.random.default_rng(0)  # Jitter only, so the picture is the same each time.
    for i, (values, color) in enumerate(zip(data, colors, strict=True), start=1):
        mean, half = mean_confidence_interval(values)
        ax.bar(i, mean, width=0.6, color=color, edgecolor="black", linewidth=0.6)
        # Counts are never negative: the interval is drawn from 0 at the lowest.
        ax.errorbar(i, mean, yerr=[[min(half, mean)], [half]], color="black", capsize=4,
                    linewidth=1)
        ax.scatter(i + rng.uniform(-0.15, 0.15, len(values)), values, s=6, color="black",
                   alpha=0.5, zorder=3)
    ax.set_ylabel("mean, 95% CI", fontsize=7)


def write_boxplots(table: pd.DataFrame, results: StudyResults, path: Path) -> Path:
    """One panel per metric, conditions in the paper's order, stars on significant effects:
    box plots, and for the block counts (``COUNT_METRICS``) bars of the mean with its 95%
    confidence interval."""
    # Lazy: matplotlib loads only to draw a figure.
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # After choosing the file-only Agg backend.

    metrics = results.metrics
    cols = min(4, max(1, len(metrics)))
    rows = math.ceil(len(metrics) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.4 * rows), squeeze=False)
    stats = results.statistics.set_index(["metric", "effect"])
    colors = ("#bdbdbd", "#6baed6", "#fd8d3c", "#74c476")
    for ax, metric in zip(axes.flat, metrics, strict=False):
        data = [table.loc[table["condition"] == c, metric].dropna().to_numpy(float)
                for c in CONDITIONS]
        if metric in COUNT_METRICS:
            _DrawCounts(ax, data, colors)
        else:
            box = ax.boxplot(data, patch_artist=True, widths=0.6,
                             medianprops={"color": "black"})
            for patch, color in zip(box["boxes"], colors, strict=True):
                patch.set_facecolor(color)
        ax.set_xticks(range(1, len(CONDITIONS) + 1), CONDITIONS, fontsize=8)
        marks = [f"{EFFECT_NAMES[e]} {stars(stats.loc[(metric, e), 'p'])}" for e in EFFECTS
                 if stats.loc[(metric, e), "significant"]]
        test = stats.loc[(metric, "va"), "test"]
        ax.set_title(metric + ("\n" + ", ".join(marks) if marks else "\n(n.s.)"), fontsize=9)
        ax.set_xlabel(test, fontsize=7)
        ax.tick_params(axis="y", labelsize=7)
    for ax in list(axes.flat)[len(metrics):]:
        ax.axis("off")
    fig.suptitle("Per condition (box plots; block counts: mean and 95% CI); * p < .05, "
                 "** p < .01, *** p < .001", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_report(table: pd.DataFrame, results: StudyResults, out_dir: str | Path) -> Path:
    """Write report.md, statistics.csv, boxplots.png (and posthoc.csv, scored_table.csv)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    table = results.table if results.table is not None else table
    stats = results.statistics
    stats.to_csv(out / STATISTICS, index=False)
    if not results.posthoc.empty:
        results.posthoc.to_csv(out / POSTHOC, index=False)
    if results.scored_columns:
        table.to_csv(out / SCORED_TABLE, index=False)
    write_boxplots(table, results, out / BOXPLOTS)

    n = table["participant"].nunique()
    lines = [
        "# Study analysis", "",
        f"{n} participants × {len(CONDITIONS)} conditions ({', '.join(CONDITIONS)}), "
        f"{len(results.metrics)} metrics, alpha = {results.alpha:g}.", "",
        "## Method", "",
        "- Normality: Shapiro-Wilk on each condition's values; a metric is normal when no "
        "condition rejects (a condition whose values are all equal counts as not normal).",
        "- Normal metrics: two-way repeated-measures ANOVA (pingouin `rm_anova`, within = va, "
        "mmipn). Otherwise: Aligned Rank Transform ANOVA (Wobbrock et al. 2011): for each "
        "effect the data are aligned for it, ranked, and the effect is read from a "
        "full-factorial RM-ANOVA on the ranks.",
        f"- {SPHERICITY_NOTE}",
        "- η² is the generalized eta squared (pingouin `ng2`), the effect size the paper's "
        "values correspond to; statistics.csv also has the partial eta squared.",
        "- Post-hoc simple effects only when the interaction is significant: paired t-tests "
        "(normal) or Wilcoxon signed-rank tests, Bonferroni-adjusted over four comparisons.",
        "",
    ]
    if results.scored_columns:
        lines += [f"Questionnaire scores computed from the item columns: "
                  f"{', '.join(results.scored_columns)} (see {SCORED_TABLE}).", ""]
    if results.dropped:
        lines += ["Participants left out of a metric for a missing value in some condition:", ""]
        lines += [f"- {m}: {len(p)} dropped ({', '.join(p)})" for m, p in results.dropped.items()]
        lines += [""]

    lines += ["## Results", ""]
    summary = []
    for metric in results.metrics:
        rows = stats[stats["metric"] == metric].set_index("effect")
        first = rows.iloc[0]
        normality = "n/a" if first["test"] == "not analysed" else (
            "normal" if first["normal"] else "not normal") + (
            f" (min p = {_decimal(first['normality_p'])})"
            if np.isfinite(first["normality_p"]) else "")
        summary.append({
            "metric": metric, "n": int(first["n_participants"]), "test": first["test"],
            "normality (Shapiro-Wilk)": normality,
            **{EFFECT_NAMES[e]: format_effect(rows.loc[e]) + (
                f" {stars(rows.loc[e, 'p'])}" if rows.loc[e, "significant"] else "")
               for e in EFFECTS},
        })
    lines += [_md_table(pd.DataFrame(summary)), ""]
    notes = stats.loc[stats["note"].astype(bool), ["metric", "note"]].drop_duplicates()
    if not notes.empty:
        lines += [f"- {r.metric}: {r.note}" for r in notes.itertuples()] + [""]

    lines += ["## Post-hoc simple effects", ""]
    if results.posthoc.empty:
        lines += ["No interaction was significant, so no post-hoc tests were run (each main "
                  "effect has two levels and needs none).", ""]
    else:
        ph = results.posthoc.copy()
        ph["p"] = ph["p"].map(format_p)
        ph["p (Bonferroni)"] = ph.pop("p_bonferroni").map(format_p)
        ph["statistic"] = ph["statistic"].map(lambda v: f"{v:.3f}")
        ph["mean_difference"] = ph["mean_difference"].map(lambda v: f"{v:.4g}")
        lines += [_md_table(ph[["metric", "factor", "at", "comparison", "test", "statistic",
                                "mean_difference", "p", "p (Bonferroni)"]]), ""]

    lines += ["## Means per condition (mean ± SD, all available values)", "",
              _md_table(_descriptives(table, results.metrics)), ""]
    if {"successes", "attempts"} <= set(table.columns):
        lines += [_PooledSuccessRates(table), ""]
    mechanics = [c for c in MECHANICS_METRICS if c in table.columns and table[c].notna().any()]
    if mechanics:
        lines += ["## Mechanics per condition (mean ± SD over participants)", "",
                  "What the simulated operator did, per attempt with a grasp decision or a "
                  "timeout: corrective strokes (all, and by the largest part of the "
                  "misalignment each corrects), their mean size, the share of its looks at a "
                  "TCP still moving, and the seconds of each part of an attempt "
                  "(`mirage_drake/operator_model/mechanics.py`).", "",
                  _md_table(_descriptives(table, mechanics)), ""]

    lines += ["## Normality per condition (Shapiro-Wilk p)", ""]
    cells = []
    for metric in results.metrics:
        rows = results.normality[results.normality["metric"] == metric].set_index("condition")
        cells.append({"metric": metric, **{
            c: _decimal(rows.loc[c, "p"]) if np.isfinite(rows.loc[c, "p"])
            else "constant" if rows.loc[c, "n"] >= 3 else "n/a" for c in CONDITIONS}})
    norm = pd.DataFrame(cells).set_index("metric")
    lines += [_md_table(norm.reset_index()), ""]

    comparison = comparison_with_paper(table, results)
    lines += ["## The paper vs this study", ""]
    if comparison.empty:
        lines += ["None of the analysed metrics is one the paper reports.", ""]
    else:
        agree = (comparison["agree"] == "yes").sum()
        compared = (comparison["agree"] != "n/a").sum()
        lines += [f"{agree} of {compared} effects the paper reports agree in "
                  "significance (and, where both are significant, in direction; ↑ the factor "
                  "raises the metric, ↓ lowers it).", "", _md_table(comparison), ""]
        missing = sorted({e.metric for e in PAPER_EFFECTS} - set(results.metrics))
        if missing:
            lines += [f"Not in this table: {', '.join(missing)}.", ""]
    path = out / REPORT
    path.write_text("\n".join(lines), encoding="utf-8")
    return path
