"""The study statistics of ``mirage analyze``: ANOVA, ART, post-hoc, validation, report, CLI."""

from __future__ import annotations

import argparse
import struct

import numpy as np
import pandas as pd
import pytest
from scipy import stats
from statsmodels.stats.anova import AnovaRM

from mirage_drake.cli import analyze as analyze_cli
from mirage_drake.core.errors import MirageError, StudyError
from mirage_drake.study.paper_results import PAPER_EFFECTS, paper_effect
from mirage_drake.study.report import comparison_with_paper, format_effect, format_p, write_report
from mirage_drake.study.statistics import (
    CONDITION_FACTORS,
    CONDITIONS,
    align_and_rank,
    analyze_table,
    art_anova_2x2,
    load_table,
    metric_columns,
    rm_anova_2x2,
    validate_table,
)

ORDERS = ("baseline-va-mirage-mmipn", "va-mmipn-baseline-mirage", "mmipn-mirage-va-baseline",
          "mirage-baseline-mmipn-va")


def synthetic_table(n=16, seed=0, va_effect=2.0, mmipn_effect=0.0, interaction=0.0,
                    noise=1.0):
    """A tidy table with planted effects: y = subject + va*a + mmipn*b + va*mmipn*c + noise."""
    rng = np.random.default_rng(seed)
    rows = []
    for s in range(n):
        subject = rng.normal(0.0, 1.0)
        for condition in CONDITIONS:
            va, mmipn = CONDITION_FACTORS[condition]
            y = (10 + subject + va_effect * va + mmipn_effect * mmipn
                 + interaction * va * mmipn + rng.normal(0.0, noise))
            rows.append({"participant": f"P{s + 1:02d}", "order": ORDERS[s % 4],
                         "condition": condition, "va": va, "mmipn": mmipn,
                         "position": ORDERS[s % 4].split("-").index(condition) + 1,
                         "operator": "nominal", "blocks": 10, "attempts": 40,
                         "successes": int(rng.integers(20, 40)),
                         "mean_grasp_time_s": y, "wall_time_s": 1.0})
    return pd.DataFrame(rows)


def test_rm_anova_finds_the_planted_effect_and_matches_statsmodels():
    table = synthetic_table()
    result = rm_anova_2x2(table, "mean_grasp_time_s").set_index("effect")
    assert result.loc["va", "significant"] and result.loc["va", "p"] < 1e-4
    assert not result.loc["mmipn", "significant"]
    assert (result["df1"] == 1).all() and (result["df2"] == 15).all()
    ref = AnovaRM(table, "mean_grasp_time_s", "participant", within=["va", "mmipn"]).fit()
    ref = ref.anova_table
    np.testing.assert_allclose(result.loc["va", "F"], ref.loc["va", "F Value"], rtol=1e-8)
    np.testing.assert_allclose(result.loc["mmipn", "F"], ref.loc["mmipn", "F Value"], rtol=1e-8)
    np.testing.assert_allclose(result.loc["va:mmipn", "F"], ref.loc["va:mmipn", "F Value"],
                               rtol=1e-8)
    np.testing.assert_allclose(result["p"].to_numpy(), ref["Pr > F"].to_numpy(), rtol=1e-6)
    # Partial eta squared follows from F; the generalized one is smaller (subject variance).
    f = result.loc["va", "F"]
    assert result.loc["va", "partial_eta2"] == pytest.approx(f / (f + 15))
    assert 0 < result.loc["va", "eta2"] < result.loc["va", "partial_eta2"]


# Higgins, Blair & Tashtoush (1990), Table 1: a 3x3 between-subjects design, 4 per cell; as
# shipped with ARTool (Kay & Wobbrock, R package, data(Higgins1990Table1)). The ranks are
# ARTool's reference data(Higgins1990Table1.art), made by the original ARTool of Wobbrock,
# Findlater, Gergle & Higgins (CHI 2011); the F values of the ANOVAs on those ranks,
# Row 29.9925, Column 77.8668, Row:Column 0.6417 (df 2, 2, 4 and 27), are ARTool's test
# "anova.art of Higgins1990Table1 matches results of the original ARTool"
# (tests/testthat/test.anova.art.R).
HIGGINS_RESPONSE = (11.5, 10.1, 9.9, 10.6, 9.0, 7.4, 8.8, 8.8, 3.8, 6.3, 4.9, 5.3,
                    9.9, 9.8, 9.3, 9.1, 9.3, 7.4, 7.7, 7.9, 4.1, 6.3, 5.5, 5.4,
                    13.9, 16.0, 14.2, 15.2, 13.0, 13.4, 11.2, 12.8, 9.6, 9.6, 11.0, 13.4)
HIGGINS_ART = {
    "Row": (23, 10, 7, 16, 20, 3, 18.5, 18.5, 2, 24, 13, 17, 15, 14, 8, 5, 22, 4, 6, 9, 1,
            21, 12, 11, 28, 35, 29, 32, 33, 34, 25, 31, 26.5, 26.5, 30, 36),
    "Column": (35, 28.5, 26.5, 31, 22, 13, 19.5, 19.5, 3, 11.5, 5, 9, 33.5, 32, 30, 28.5, 25,
               14, 15, 16, 4, 10, 8, 6, 24, 36, 26.5, 33.5, 21, 23, 11.5, 18, 1.5, 1.5, 7, 17),
    "Row:Column": (34, 17, 14, 26, 31, 5, 27.5, 27.5, 1, 30, 8, 13, 21, 19.5, 11.5, 10, 35,
                   11.5, 16, 19.5, 3, 32, 23, 22, 4, 33, 9, 24, 18, 25, 2, 15, 6.5, 6.5, 29, 36),
}
HIGGINS_F = {"Row": 29.9925, "Column": 77.8668, "Row:Column": 0.6417}


def higgins_table():
    return pd.DataFrame({"Row": np.repeat(["r1", "r2", "r3"], 12),
                         "Column": np.tile(np.repeat(["c1", "c2", "c3"], 4), 3),
                         "Response": HIGGINS_RESPONSE})


@pytest.mark.parametrize("effect", ["Row", "Column", "Row:Column"])
def test_aligned_ranks_reproduce_the_original_artool(effect):
    import statsmodels.formula.api as smf
    from statsmodels.stats.anova import anova_lm

    data = higgins_table()
    ranked = align_and_rank(data, "Response", ["Row", "Column"], effect.split(":"))
    np.testing.assert_array_equal(ranked["rank"].to_numpy(), HIGGINS_ART[effect])
    # The full-factorial ANOVA on those ranks, read for the effect aligned for.
    data["rank"] = ranked["rank"]
    table = anova_lm(smf.ols("rank ~ C(Row) * C(Column)", data=data).fit(), typ=1)  # Balanced.
    term = {"Row": "C(Row)", "Column": "C(Column)", "Row:Column": "C(Row):C(Column)"}[effect]
    assert table.loc[term, "F"] == pytest.approx(HIGGINS_F[effect], abs=5e-5)


def _reference_art(table, metric, effect):
    """ART computed by hand, independently: explicit cell/marginal means, then AnovaRM."""
    cell = table.groupby(["va", "mmipn"])[metric].mean()
    a = table.groupby("va")[metric].mean()
    b = table.groupby("mmipn")[metric].mean()
    grand = table[metric].mean()
    rows = []
    for _, r in table.iterrows():
        i, j = r["va"], r["mmipn"]
        residual = r[metric] - cell[(i, j)]
        est = {"va": a[i] - grand, "mmipn": b[j] - grand,
               "va:mmipn": cell[(i, j)] - a[i] - b[j] + grand}[effect]
        rows.append(residual + est)
    data = table[["participant", "va", "mmipn"]].copy()
    data["r"] = stats.rankdata(np.round(rows, 12))
    return AnovaRM(data, "r", "participant", within=["va", "mmipn"]).fit().anova_table


def test_art_anova_within_subjects_matches_a_hand_computed_art():
    table = synthetic_table(seed=3, va_effect=1.0, interaction=1.5)
    table["mean_grasp_time_s"] = np.exp(table["mean_grasp_time_s"] / 3)  # Skewed.
    art = art_anova_2x2(table, "mean_grasp_time_s").set_index("effect")
    assert (art["test"] == "ART ANOVA").all()
    for effect in ("va", "mmipn", "va:mmipn"):
        ref = _reference_art(table, "mean_grasp_time_s", effect)
        assert art.loc[effect, "F"] == pytest.approx(ref.loc[effect, "F Value"], rel=1e-8)
        assert art.loc[effect, "df2"] == 15


def test_non_normal_metric_uses_art_and_interaction_triggers_bonferroni_posthoc():
    rng = np.random.default_rng(7)
    table = synthetic_table(seed=7, va_effect=0.0, interaction=0.0)
    # Heavy-tailed counts with a crossover interaction: VA helps without MMIPN, hurts with it.
    effect = {"baseline": 0, "va": 6, "mmipn": 6, "mirage": 0}
    table["bad_blocks"] = [effect[c] + int(rng.poisson(0.3)) * int(rng.random() < 0.3) * 10
                           for c in table["condition"]]
    results = analyze_table(table, metrics=["bad_blocks"])
    row = results.statistics.set_index("effect")
    assert (row["test"] == "ART ANOVA").all() and not row["normal"].any()
    assert row.loc["va:mmipn", "significant"]
    ph = results.posthoc
    assert len(ph) == 4 and (ph["test"] == "Wilcoxon signed-rank").all()
    np.testing.assert_allclose(ph["p_bonferroni"], np.minimum(ph["p"] * 4, 1.0))
    assert set(ph["comparison"]) == {"va vs baseline", "mirage vs mmipn", "mmipn vs baseline",
                                     "mirage vs va"}


def test_parametric_posthoc_uses_paired_t_and_caps_at_one():
    table = synthetic_table(seed=11, va_effect=0.0, interaction=3.0, noise=0.5)
    results = analyze_table(table, metrics=["mean_grasp_time_s"])
    stats_ = results.statistics.set_index("effect")
    if not stats_["normal"].iloc[0]:
        pytest.skip("this seed happens to fail Shapiro-Wilk")
    assert stats_.loc["va:mmipn", "significant"]
    ph = results.posthoc
    assert (ph["test"] == "paired t-test").all()
    wide = table.pivot(index="participant", columns="condition", values="mean_grasp_time_s")
    p = stats.ttest_rel(wide["va"], wide["baseline"]).pvalue
    first = ph.set_index("comparison").loc["va vs baseline"]
    assert first["p"] == pytest.approx(p)
    assert first["p_bonferroni"] == pytest.approx(min(4 * p, 1.0))
    assert (ph["p_bonferroni"] <= 1.0).all()


def test_missing_cells_drop_the_participant_for_that_metric_only():
    table = synthetic_table()
    table.loc[(table["participant"] == "P03") & (table["condition"] == "va"),
              "mean_grasp_time_s"] = np.nan
    results = analyze_table(table)
    s = results.statistics.set_index(["metric", "effect"])
    assert s.loc[("mean_grasp_time_s", "va"), "n_participants"] == 15
    assert s.loc[("mean_grasp_time_s", "va"), "n_dropped"] == 1
    assert s.loc[("mean_grasp_time_s", "va"), "df2"] == 14
    assert s.loc[("successes", "va"), "n_participants"] == 16
    assert results.dropped == {"mean_grasp_time_s": ["P03"]}


def test_metric_columns_skip_bookkeeping_and_keep_user_columns():
    table = synthetic_table()
    table["workload_score"] = 1.0
    table["notes"] = "fine"
    assert metric_columns(validate_table(table)) == ["successes", "mean_grasp_time_s",
                                                     "workload_score"]


@pytest.mark.parametrize("breakage, message", [
    (lambda t: t.drop(columns="condition"), "lacks the column"),
    (lambda t: t[~((t["participant"] == "P05") & (t["condition"] == "mirage"))],
     "P05 has no row for condition"),
    (lambda t: pd.concat([t, t.iloc[[0]]]), "more than one row"),
    (lambda t: t.assign(successes=t["successes"].astype(object).where(t.index != 4, "lots")),
     "non-numeric"),
    (lambda t: t.assign(condition=t["condition"].replace("va", "VA-on")), "Unknown condition"),
    (lambda t: t.assign(va=t["mmipn"]), "needs va, mmipn"),
])
def test_bad_tables_say_what_is_wrong(breakage, message):
    with pytest.raises(StudyError, match=message) as info:
        analyze_table(breakage(synthetic_table()))
    assert isinstance(info.value, MirageError)


def test_load_table_from_a_directory_or_a_csv(tmp_path):
    table = synthetic_table()
    table.to_csv(tmp_path / "study.csv", index=False)
    loaded = load_table(tmp_path)
    assert loaded["participant"].iloc[0] == "P01" and len(loaded) == 64
    assert len(load_table(tmp_path / "study.csv")) == 64
    with pytest.raises(StudyError, match="No such table"):
        load_table(tmp_path / "missing.csv")
    (tmp_path / "empty").mkdir()
    with pytest.raises(StudyError, match="has no study.csv"):
        load_table(tmp_path / "empty")


def test_constant_metric_is_reported_not_crashed():
    table = synthetic_table()
    table["bad_blocks"] = 0
    s = analyze_table(table).statistics.set_index(["metric", "effect"])
    assert not s.loc[("bad_blocks", "va"), "significant"]
    assert "no variance" in s.loc[("bad_blocks", "va"), "note"]


def test_format_follows_the_paper():
    row = {"F": 12.3149, "df1": 1, "df2": 15, "p": 0.00318, "eta2": 0.15123}
    assert format_effect(row) == "F(1,15) = 12.31, p = .003, η² = .151"
    assert format_p(0.0004) == "p < .001"


def test_paper_effects_are_the_papers_numbers():
    e = paper_effect("mean_grasp_time_s", "mmipn")
    assert (e.F, e.p_bound, e.eta2, e.direction, e.significant) == (25.50, "<.001", .221, -1,
                                                                    True)
    assert paper_effect("successes", "va").p == .680
    assert paper_effect("hand_speed_m_s", "va:mmipn").p == .359
    # Nine objective effects (MMIPN x4, grasp time x2, VA movement x3) and SUS presence.
    assert sum(e.significant for e in PAPER_EFFECTS) == 10


def _png_size(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def test_write_report_writes_the_files(tmp_path):
    table = synthetic_table()
    results = analyze_table(table)
    report = write_report(table, results, tmp_path / "report")
    text = report.read_text()
    row = results.statistics.set_index(["metric", "effect"]).loc[("mean_grasp_time_s", "va")]
    assert format_effect(row) in text
    assert "F(1,15) = " in text and "Sphericity" in text and "The paper vs this study" in text
    assert "| mean_grasp_time_s | va |" in text
    csv = pd.read_csv(tmp_path / "report" / "statistics.csv")
    assert len(csv) == 3 * len(results.metrics)
    width, height = _png_size(tmp_path / "report" / "boxplots.png")
    assert width > 200 and height > 200
    assert not (tmp_path / "report" / "scored_table.csv").exists()


def test_cli_run_on_a_csv(tmp_path, capsys):
    path = tmp_path / "pilot.csv"
    synthetic_table().to_csv(path, index=False)
    parser = argparse.ArgumentParser()
    analyze_cli.add_arguments(parser)
    assert analyze_cli.run(parser.parse_args([str(path)])) == 0
    out = capsys.readouterr().out
    assert "report:" in out and "mean_grasp_time_s" in out
    assert (tmp_path / "pilot_report" / "report.md").is_file()
    assert analyze_cli.run(parser.parse_args([str(path), "--out", str(tmp_path / "r")])) == 0
    assert (tmp_path / "r" / "boxplots.png").is_file()


def test_comparison_with_the_paper():
    # VA lowers the grasp time (as in the paper), MMIPN does nothing (the paper: lowers it).
    table = synthetic_table(va_effect=-2.0)
    results = analyze_table(table, metrics=["mean_grasp_time_s"])
    rows = comparison_with_paper(results.table, results).set_index("effect")
    assert rows.loc["va", "agree"] == "yes" and "↓" in rows.loc["va", "this study"]
    assert rows.loc["mmipn", "agree"] == "no"
    assert rows.loc["va:mmipn", "agree"] == "yes"
    # The same effect in the opposite direction disagrees.
    results = analyze_table(synthetic_table(va_effect=2.0), metrics=["mean_grasp_time_s"])
    rows = comparison_with_paper(results.table, results).set_index("effect")
    assert rows.loc["va", "agree"] == "no"


def test_block_counts_get_a_mean_with_its_confidence_interval():
    """0/1 counts per participant are drawn as a mean with a Student-t 95% interval."""
    from mirage_drake.study.report import COUNT_METRICS, mean_confidence_interval

    assert {"perfect_blocks", "bad_blocks"} <= set(COUNT_METRICS)
    mean, half = mean_confidence_interval(np.array([0, 1, 1, 1]))
    assert mean == 0.75
    assert half == pytest.approx(0.25 * 3.182446, rel=1e-5)  # sem x t(0.975, 3)
    assert mean_confidence_interval(np.array([1.0])) == (1.0, 0.0)


def test_the_report_gives_the_pooled_success_rate_beside_the_mean(tmp_path):
    """Participants 1 of 2 attempts, 9 of 10 and 4 of 4, in every condition: the mean of their
    rates is 0.8, the pooled rate 14 of 16 = 0.875; the report says the second."""
    rows = [{"participant": p, "condition": c, "va": va, "mmipn": mm, "attempts": n,
             "successes": s, "success_rate": s / n}
            for p, n, s in (("1", 2, 1), ("2", 10, 9), ("3", 4, 4))
            for c, (va, mm) in {"baseline": (0, 0), "va": (1, 0), "mmipn": (0, 1),
                                "mirage": (1, 1)}.items()]
    table = pd.DataFrame(rows)
    text = write_report(table, analyze_table(table, metrics=["success_rate"]),
                        tmp_path / "report").read_text()
    assert "pooled over participants" in text and "baseline 0.875 (14 of 16)" in text
