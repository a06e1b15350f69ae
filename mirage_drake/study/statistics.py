"""The paper's analysis of its 2x2 within-subjects study (VA off/on x MMIPN off/on).

Per metric, as in the paper's Results section:

1. Shapiro-Wilk normality of each condition's values (the metric is "normal" when no condition
   rejects at alpha).
2. Normal: a two-way repeated-measures ANOVA (pingouin), ``F(1, n-1)``. Not normal: the Aligned
   Rank Transform ANOVA (Wobbrock et al., CHI 2011): the data are aligned for each effect,
   ranked, and a full-factorial RM-ANOVA on those ranks gives that effect alone.
3. Sphericity: with two levels per factor every effect has one degree of freedom, so sphericity
   holds trivially (Mauchly's W is undefined, Greenhouse-Geisser epsilon is 1); no test is run.
4. Post-hoc simple effects only where the interaction is significant: paired t-tests (normal)
   or Wilcoxon signed-rank tests (not normal), Bonferroni-adjusted over the four comparisons.

Effect size: the generalized eta squared (Olejnik & Algina 2003; Bakeman 2005), pingouin's
``ng2``. The paper's eta squared values (e.g. .151 with F(1,15) = 12.31, where the partial
eta squared would be .45) can only be generalized ones. The partial eta squared is reported
next to it.

A participant with a missing value (NaN) of a metric in any condition is dropped from that
metric's analysis only; the results say how many.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from mirage_drake.core.conditions import CONDITIONS
from mirage_drake.core.errors import StudyError
from mirage_drake.operator_model.mechanics import MECHANICS_METRICS
from mirage_drake.study.questionnaires import ITEM_COLUMNS, score_questionnaires

STUDY_TABLE = "study.csv"
# condition -> (va, mmipn), the paper's Table of conditions.
CONDITION_FACTORS = {"baseline": (0, 0), "va": (1, 0), "mmipn": (0, 1), "mirage": (1, 1)}
FACTORS = ("va", "mmipn")
EFFECTS = ("va", "mmipn", "va:mmipn")
REQUIRED_COLUMNS = ("participant", "condition", "va", "mmipn")
# The outcomes of ``mirage sim`` the paper analyses, in its order.
OUTCOME_METRICS = ("successes", "success_rate", "perfect_blocks", "bad_blocks",
                   "mean_grasp_time_s", "mean_block_time_s", "hand_path_length_m",
                   "distance_per_success_m", "hand_speed_m_s")
# Columns that describe a run rather than measure an outcome.
BOOKKEEPING_COLUMNS = frozenset({"participant", "order", "condition", "va", "mmipn", "attempts",
                                 "sim_time_s", "wall_time_s", "blocks", "seed", "operator",
                                 "recording", "run", "position", "task_seed",
                                 "participant_seed"})
# What the simulated operator did (operator_model.mechanics): described per condition in the
# report, to explain the effects, not tested as outcomes.
MECHANICS_COLUMNS = frozenset(MECHANICS_METRICS)
ALPHA = 0.05
SPHERICITY_NOTE = ("Sphericity: each factor has two levels, so every effect has one degree of "
                   "freedom and sphericity holds trivially (Mauchly's test is undefined, the "
                   "Greenhouse-Geisser epsilon is 1); no correction is needed.")
RESULT_COLUMNS = ("metric", "effect", "test", "F", "df1", "df2", "p", "eta2", "partial_eta2",
                  "significant", "normality_p", "normal", "n_participants", "n_dropped", "note")


@dataclass
class StudyResults:
    """What ``analyze_table`` found: tidy statistics, post-hoc tests and what was left out."""

    statistics: pd.DataFrame  # One row per metric x effect, columns RESULT_COLUMNS.
    posthoc: pd.DataFrame  # One row per simple-effect comparison (may be empty).
    normality: pd.DataFrame  # One row per metric x condition: Shapiro-Wilk W, p.
    table: pd.DataFrame  # The validated table, with questionnaire scores added.
    metrics: list[str] = field(default_factory=list)
    scored_columns: list[str] = field(default_factory=list)
    dropped: dict[str, list[str]] = field(default_factory=dict)  # metric -> participants
    alpha: float = ALPHA


def load_table(path: str | Path) -> pd.DataFrame:
    """The tidy table from a CSV file, or from ``study.csv`` in a study directory."""
    path = Path(path)
    if path.is_dir():
        path = path / STUDY_TABLE
        if not path.is_file():
            raise StudyError(f"{path.parent} has no {STUDY_TABLE}. Give the directory "
                             "`mirage study` wrote, or the CSV table itself.")
    elif not path.is_file():
        raise StudyError(f"No such table: {path}. Give a CSV file or a study directory.")
    try:
        table = pd.read_csv(path, dtype={"participant": str, "condition": str, "order": str})
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as e:
        raise StudyError(f"Cannot read {path} as a CSV table: {e}") from e
    return table


def metric_columns(table: pd.DataFrame) -> list[str]:
    """The columns to analyse: the paper's outcomes present, then any other numeric column."""
    known = [m for m in OUTCOME_METRICS if m in table.columns]
    others = [c for c in table.columns
              if c not in BOOKKEEPING_COLUMNS and c not in ITEM_COLUMNS and c not in known
              and c not in MECHANICS_COLUMNS
              and pd.api.types.is_numeric_dtype(table[c]) and not pd.api.types.is_bool_dtype(
                  table[c])]
    return known + others


def validate_table(table: pd.DataFrame) -> pd.DataFrame:
    """A checked copy: every participant has each condition once, factors match conditions."""
    missing = [c for c in REQUIRED_COLUMNS if c not in table.columns]
    if missing:
        raise StudyError(f"The table lacks the column(s) {', '.join(missing)}. A study table "
                         f"needs {', '.join(REQUIRED_COLUMNS)} and one column per metric "
                         "(one row per participant x condition).")
    if table.empty:
        raise StudyError("The table has no rows; run the study first.")
    table = table.copy()
    table["participant"] = table["participant"].astype(str)
    table["condition"] = table["condition"].astype(str).str.strip()
    unknown = sorted(set(table["condition"]) - set(CONDITIONS))
    if unknown:
        raise StudyError(f"Unknown condition(s) {unknown}; the conditions are "
                         f"{', '.join(CONDITIONS)}.")
    for factor in FACTORS:
        values = pd.to_numeric(table[factor], errors="coerce")
        if values.isna().any() or not values.isin([0, 1]).all():
            raise StudyError(f"Column {factor!r} must be 0 or 1 in every row; found "
                             f"{sorted(set(table[factor].astype(str)))}.")
        table[factor] = values.astype(int)
    expected = table["condition"].map(CONDITION_FACTORS)
    actual = list(zip(table["va"], table["mmipn"], strict=True))
    wrong = [i for i, (e, a) in enumerate(zip(expected, actual, strict=True)) if e != a]
    if wrong:
        row = table.iloc[wrong[0]]
        raise StudyError(f"Row {wrong[0] + 2} (participant {row['participant']}): condition "
                         f"{row['condition']!r} needs va, mmipn = "
                         f"{CONDITION_FACTORS[row['condition']]}, not ({row['va']}, "
                         f"{row['mmipn']}).")
    counts = table.groupby(["participant", "condition"]).size().unstack(fill_value=0)
    counts = counts.reindex(columns=list(CONDITIONS), fill_value=0)
    for participant, row in counts.iterrows():
        absent = [c for c in CONDITIONS if row[c] == 0]
        repeated = [c for c in CONDITIONS if row[c] > 1]
        if absent:
            raise StudyError(f"Participant {participant} has no row for condition(s) "
                             f"{', '.join(absent)}. Every participant needs all four "
                             "conditions (finish or resume the study, or remove the "
                             "participant).")
        if repeated:
            raise StudyError(f"Participant {participant} has more than one row for "
                             f"condition(s) {', '.join(repeated)}; keep one row per "
                             "participant x condition.")
    if len(counts) < 3:
        raise StudyError(f"The table has {len(counts)} participant(s); the analysis needs at "
                         "least 3.")
    for column in table.columns:
        if column in BOOKKEEPING_COLUMNS or column in ITEM_COLUMNS:
            continue
        if pd.api.types.is_numeric_dtype(table[column]):
            continue
        numbers = pd.to_numeric(table[column], errors="coerce")
        text = table[column].notna() & numbers.isna()
        if column in OUTCOME_METRICS or numbers.notna().any():
            raise StudyError(f"Metric column {column!r} has non-numeric value(s) "
                             f"{sorted(set(table.loc[text, column].astype(str)))[:3]}; "
                             "give numbers (leave a cell empty for a missing value).")
    return table


def _wide(table: pd.DataFrame, metric: str) -> pd.DataFrame:
    """participant x condition values of one metric."""
    return table.pivot(index="participant", columns="condition", values=metric)[list(CONDITIONS)]


def complete_cases(table: pd.DataFrame, metric: str) -> tuple[pd.DataFrame, list[str]]:
    """The rows of the participants with a value of ``metric`` in all four conditions."""
    wide = _wide(table, metric)
    dropped = sorted(wide.index[wide.isna().any(axis=1)])
    kept = table[~table["participant"].isin(dropped)]
    return kept[["participant", "condition", "va", "mmipn", metric]].copy(), dropped


def normality(table: pd.DataFrame, metric: str) -> pd.DataFrame:
    """Shapiro-Wilk W and p of each condition (NaN when a condition's values are all equal)."""
    rows = []
    for condition in CONDITIONS:
        values = table.loc[table["condition"] == condition, metric].dropna().to_numpy(float)
        if len(values) < 3 or np.ptp(values) == 0:
            w, p = np.nan, np.nan
        else:
            w, p = stats.shapiro(values)
        rows.append({"metric": metric, "condition": condition, "W": float(w), "p": float(p),
                     "n": len(values)})
    return pd.DataFrame(rows)


def is_normal(normality_table: pd.DataFrame, alpha: float = ALPHA) -> bool:
    """True when no condition rejects normality; a constant condition counts as not normal."""
    p = normality_table["p"].to_numpy(float)
    return bool(np.all(~np.isnan(p)) and np.all(p >= alpha))


def _anova(data: pd.DataFrame, dv: str) -> pd.DataFrame:
    """pingouin's two-way RM-ANOVA, rows indexed by effect ``va``, ``mmipn``, ``va:mmipn``."""
    # Lazy: pingouin loads only for the ANOVA.
    import pingouin as pg

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # 0/0 of a metric without variance.
        aov = pg.rm_anova(data=data, dv=dv, within=list(FACTORS), subject="participant",
                          detailed=True, effsize="ng2")
    aov["effect"] = aov["Source"].str.replace(" * ", ":", regex=False)
    return aov.set_index("effect").loc[list(EFFECTS)]


def _rows(aov: pd.DataFrame, metric: str, test: str, alpha: float) -> list[dict]:
    rows = []
    for effect in EFFECTS:
        r = aov.loc[effect]
        f, df1, df2 = float(r["F"]), int(r["ddof1"]), int(r["ddof2"])
        p = float(r["p_unc"])
        partial = f * df1 / (f * df1 + df2) if np.isfinite(f) else np.nan
        rows.append({"metric": metric, "effect": effect, "test": test, "F": f, "df1": df1,
                     "df2": df2, "p": p, "eta2": float(r["ng2"]), "partial_eta2": partial,
                     "significant": bool(p < alpha) if np.isfinite(p) else False})
    return rows


def rm_anova_2x2(table: pd.DataFrame, metric: str, alpha: float = ALPHA) -> pd.DataFrame:
    """Two-way RM-ANOVA of one metric: F, df1, df2, p, generalized eta2 per effect."""
    data, _ = complete_cases(table, metric)
    return pd.DataFrame(_rows(_anova(data, metric), metric, "RM-ANOVA", alpha))


def align_and_rank(data: pd.DataFrame, dv: str, factors: tuple[str, ...] | list[str],
                   effect: tuple[str, ...] | list[str]) -> pd.DataFrame:
    """The aligned values and their average ranks for one effect (Wobbrock et al. 2011, ART).

    Step 1: residual = y - mean of its cell (the full factorial of ``factors``). Step 2: the
    estimated effect, by inclusion-exclusion of marginal means (a main effect: its level mean
    minus the grand mean; a two-way interaction: cell mean - row mean - column mean + grand
    mean). Step 3: aligned = residual + effect. Step 4: average ranks of the aligned values.
    Subjects are not part of the alignment (as in ARTool); the RM-ANOVA on the ranks accounts
    for them.
    """
    factors, effect = list(factors), list(effect)
    y = data[dv].astype(float)
    residual = y - data.groupby(factors)[dv].transform("mean")
    estimate = pd.Series(0.0, index=data.index)
    # Inclusion-exclusion over the subsets of the effect: sum (-1)^(|E|-|S|) mean_S.
    k = len(effect)
    for mask in range(1 << k):
        subset = [effect[i] for i in range(k) if mask >> i & 1]
        sign = (-1) ** (k - len(subset))
        mean = (data.groupby(subset)[dv].transform("mean") if subset
                else pd.Series(y.mean(), index=data.index))
        estimate += sign * mean
    aligned = residual + estimate
    return pd.DataFrame({"aligned": aligned, "rank": stats.rankdata(aligned.round(12))},
                        index=data.index)


def art_anova_2x2(table: pd.DataFrame, metric: str, alpha: float = ALPHA) -> pd.DataFrame:
    """ART ANOVA of one metric: per effect, an RM-ANOVA of the data aligned and ranked for it."""
    data, _ = complete_cases(table, metric)
    rows = []
    for effect in EFFECTS:
        ranked = data.copy()
        ranked["_art_rank"] = align_and_rank(data, metric, FACTORS, effect.split(":"))["rank"]
        aov = _anova(ranked, "_art_rank")
        rows.extend(r for r in _rows(aov, metric, "ART ANOVA", alpha) if r["effect"] == effect)
    return pd.DataFrame(rows)


# Simple effects: (factor tested, the other factor's level, condition off, condition on).
SIMPLE_EFFECTS = (("va", "mmipn=0", "baseline", "va"),
                  ("va", "mmipn=1", "mmipn", "mirage"),
                  ("mmipn", "va=0", "baseline", "mmipn"),
                  ("mmipn", "va=1", "va", "mirage"))


def posthoc_simple_effects(table: pd.DataFrame, metric: str, parametric: bool) -> pd.DataFrame:
    """The four simple effects, paired t (or Wilcoxon) tests with Bonferroni-adjusted p."""
    data, _ = complete_cases(table, metric)
    wide = _wide(data, metric)
    rows = []
    for factor, at, off, on in SIMPLE_EFFECTS:
        a, b = wide[off].to_numpy(float), wide[on].to_numpy(float)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            if parametric:
                res = stats.ttest_rel(b, a)
                test, statistic = "paired t-test", float(res.statistic)
            elif np.all(a == b):
                res, test, statistic = None, "Wilcoxon signed-rank", np.nan
            else:
                res = stats.wilcoxon(b, a)
                test, statistic = "Wilcoxon signed-rank", float(res.statistic)
        p = float(res.pvalue) if res is not None else 1.0
        rows.append({"metric": metric, "factor": factor, "at": at,
                     "comparison": f"{on} vs {off}", "test": test, "statistic": statistic,
                     "df": len(a) - 1 if parametric else np.nan,
                     "mean_difference": float(np.mean(b - a)), "p": p})
    out = pd.DataFrame(rows)
    out["p_bonferroni"] = np.minimum(out["p"] * len(out), 1.0)
    return out


def analyze_metric(table: pd.DataFrame, metric: str, alpha: float = ALPHA) -> dict:
    """One metric: normality, the test it calls for, and post-hoc tests when needed."""
    data, dropped = complete_cases(table, metric)
    n = data["participant"].nunique()
    norm = normality(data, metric)
    base = {"normality_p": float(norm["p"].min()) if norm["p"].notna().any() else np.nan,
            "n_participants": n, "n_dropped": len(dropped)}
    if n < 3:
        rows = [{"metric": metric, "effect": e, "test": "not analysed", "F": np.nan,
                 "df1": np.nan, "df2": np.nan, "p": np.nan, "eta2": np.nan,
                 "partial_eta2": np.nan, "significant": False, "normal": False,
                 "note": f"only {n} participant(s) with all four conditions", **base}
                for e in EFFECTS]
        return {"rows": rows, "posthoc": None, "normality": norm, "dropped": dropped}
    normal = is_normal(norm, alpha)
    result = rm_anova_2x2(data, metric, alpha) if normal else art_anova_2x2(data, metric, alpha)
    note = ""
    if not np.isfinite(result["F"]).all():
        note = "no variance within participants; F undefined"
    elif not normal:
        note = "Shapiro-Wilk rejected normality (or a condition is constant): ART ANOVA"
    rows = [{**r, **base, "normal": normal, "note": note} for r in result.to_dict("records")]
    inter = result.set_index("effect").loc["va:mmipn"]
    posthoc = (posthoc_simple_effects(data, metric, parametric=normal)
               if inter["significant"] else None)
    return {"rows": rows, "posthoc": posthoc, "normality": norm, "dropped": dropped}


def analyze_table(table: pd.DataFrame, metrics: list[str] | None = None,
                  alpha: float = ALPHA) -> StudyResults:
    """Score questionnaire items, then analyse every metric (default: ``metric_columns``)."""
    table = validate_table(table)
    table, scored = score_questionnaires(table)
    if metrics is None:
        metrics = metric_columns(table)
    unknown = [m for m in metrics if m not in table.columns]
    if unknown:
        raise StudyError(f"No metric column(s) {', '.join(unknown)} in the table; it has "
                         f"{', '.join(metric_columns(table))}.")
    if not metrics:
        raise StudyError("The table has no metric columns to analyse (numeric columns besides "
                         f"{', '.join(sorted(BOOKKEEPING_COLUMNS))}).")
    rows, posthoc, norms, dropped = [], [], [], {}
    for metric in metrics:
        out = analyze_metric(table, metric, alpha)
        rows.extend(out["rows"])
        norms.append(out["normality"])
        if out["posthoc"] is not None:
            posthoc.append(out["posthoc"])
        if out["dropped"]:
            dropped[metric] = out["dropped"]
    statistics = pd.DataFrame(rows)[list(RESULT_COLUMNS)]
    return StudyResults(statistics=statistics,
                        posthoc=pd.concat(posthoc, ignore_index=True) if posthoc
                        else pd.DataFrame(),
                        normality=pd.concat(norms, ignore_index=True), table=table,
                        metrics=list(metrics), scored_columns=scored, dropped=dropped,
                        alpha=alpha)
