"""Questionnaire scoring (NASA-TLX, UEQ, Slater-Usoh-Steed) on hand-worked answers."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from mirage_drake.core.errors import StudyError
from mirage_drake.study.questionnaires import (
    SUS_ITEMS,
    TLX_ITEMS,
    UEQ_ITEMS,
    UEQ_REVERSED,
    UEQ_SCALES,
    score_nasa_tlx,
    score_questionnaires,
    score_sus_presence,
    score_ueq,
    ueq_scale_items,
)
from mirage_drake.study.report import write_report
from mirage_drake.study.statistics import CONDITION_FACTORS, CONDITIONS, analyze_table


def test_nasa_tlx_raw():
    # Marks 10, 4, 20, 0, 15, 3 on the 21-tick scale -> x5 -> 50, 20, 100, 0, 75, 15;
    # raw TLX = (50 + 20 + 100 + 0 + 75 + 15) / 6 = 260 / 6 = 43.333...
    answers = pd.DataFrame([dict(zip(TLX_ITEMS, (10, 4, 20, 0, 15, 3), strict=True))])
    scores = score_nasa_tlx(answers).iloc[0]
    assert scores["nasa_tlx_mental"] == 50 and scores["nasa_tlx_temporal"] == 100
    assert scores["nasa_tlx_performance"] == 0 and scores["nasa_tlx_frustration"] == 15
    assert scores["nasa_tlx_raw"] == pytest.approx(260 / 6)


def test_nasa_tlx_rejects_0_to_100_values_with_a_hint():
    answers = pd.DataFrame([dict(zip(TLX_ITEMS, (55, 4, 20, 0, 15, 3), strict=True))])
    with pytest.raises(StudyError, match="divide 0-100 values by 5"):
        score_nasa_tlx(answers)


def test_ueq_item_structure_is_the_official_one():
    # 6 attractiveness items, 4 per other scale; each 4-item scale has 2 reversed items.
    assert ueq_scale_items("attractiveness") == (1, 12, 14, 16, 24, 25)
    assert ueq_scale_items("perspicuity") == (2, 4, 13, 21)
    assert ueq_scale_items("efficiency") == (9, 20, 22, 23)
    assert ueq_scale_items("dependability") == (8, 11, 17, 19)
    assert ueq_scale_items("stimulation") == (5, 6, 7, 18)
    assert ueq_scale_items("novelty") == (3, 10, 15, 26)
    for scale in UEQ_SCALES:
        items = ueq_scale_items(scale)
        assert sum(i in UEQ_REVERSED for i in items) == len(items) // 2


def _ueq(answers: dict[int, int], default=4) -> pd.Series:
    row = {f"ueq_{i}": answers.get(i, default) for i in range(1, 27)}
    return score_ueq(pd.DataFrame([row])).iloc[0]


def test_ueq_scores():
    # Everything 5: normal items 5 - 4 = +1, reversed 4 - 5 = -1; every scale is half
    # reversed (attractiveness 3 of 6), so every scale is 0.
    s = _ueq({}, default=5)
    assert all(s[f"ueq_{scale}"] == 0 for scale in UEQ_SCALES)
    # The positive end everywhere: 7 on normal items, 1 on reversed ones -> +3 everywhere.
    s = _ueq({i: 1 if i in UEQ_REVERSED else 7 for i in range(1, 27)})
    assert s["ueq_overall"] == 3 and s["ueq_pragmatic"] == 3 and s["ueq_hedonic"] == 3
    # Perspicuity answers 2: 6, 4: 3, 13: 7, 21: 1, all else 4 (-> 0):
    # item 2 6 - 4 = +2; item 4 (reversed) 4 - 3 = +1; item 13 7 - 4 = +3;
    # item 21 (reversed) 4 - 1 = +3 -> perspicuity 9 / 4 = 2.25;
    # pragmatic (2.25 + 0 + 0) / 3 = 0.75; hedonic 0; overall 9 / 26.
    s = _ueq({2: 6, 4: 3, 13: 7, 21: 1})
    assert s["ueq_perspicuity"] == 2.25 and s["ueq_efficiency"] == 0
    assert s["ueq_pragmatic"] == pytest.approx(0.75)
    assert s["ueq_hedonic"] == 0
    assert s["ueq_overall"] == pytest.approx(9 / 26)


def test_ueq_missing_item_gives_nan_and_partial_columns_fail():
    row = {f"ueq_{i}": 4 for i in range(1, 27)}
    row["ueq_5"] = np.nan
    s = score_ueq(pd.DataFrame([row])).iloc[0]
    assert np.isnan(s["ueq_stimulation"]) and np.isnan(s["ueq_overall"])
    assert s["ueq_novelty"] == 0
    with pytest.raises(StudyError, match="lacks ueq_26"):
        score_ueq(pd.DataFrame([{f"ueq_{i}": 4 for i in range(1, 26)}]))
    with pytest.raises(StudyError, match="non-numeric"):
        score_ueq(pd.DataFrame([{**{f"ueq_{i}": 4 for i in range(1, 27)}, "ueq_3": "good"}]))
    with pytest.raises(StudyError, match="1..7"):
        score_ueq(pd.DataFrame([{**{f"ueq_{i}": 4 for i in range(1, 27)}, "ueq_3": 0}]))


def test_sus_presence():
    # Answers 7, 6, 5, 3, 6, 1: items 1, 2 and 5 are 6 or 7 -> count 3;
    # mean (7 + 6 + 5 + 3 + 6 + 1) / 6 = 28 / 6.
    answers = pd.DataFrame([dict(zip(SUS_ITEMS, (7, 6, 5, 3, 6, 1), strict=True))])
    s = score_sus_presence(answers).iloc[0]
    assert s["sus_presence_count"] == 3
    assert s["sus_presence_mean"] == pytest.approx(28 / 6)


def test_no_items_no_scores():
    table, scored = score_questionnaires(pd.DataFrame({"participant": ["P1"], "x": [1.0]}))
    assert scored == [] and list(table.columns) == ["participant", "x"]


def human_table(seed=0, n=16):
    """A human-study table: performance metrics plus the three questionnaires' items."""
    rng = np.random.default_rng(seed)
    rows = []
    for s in range(n):
        for condition in CONDITIONS:
            va, mmipn = CONDITION_FACTORS[condition]
            row = {"participant": f"P{s}", "order": "baseline-va-mirage-mmipn",
                   "condition": condition, "va": va, "mmipn": mmipn,
                   "successes": int(rng.integers(20, 40))}
            row.update({c: int(rng.integers(0, 21)) for c in TLX_ITEMS})
            row.update({c: int(rng.integers(1, 8)) for c in UEQ_ITEMS})
            # Presence planted: MMIPN on answers high.
            row.update({c: int(min(7, rng.integers(1, 6) + 3 * mmipn)) for c in SUS_ITEMS})
            rows.append(row)
    return pd.DataFrame(rows)


def test_analyze_scores_items_and_analyses_the_scores(tmp_path):
    table = human_table()
    results = analyze_table(table)
    assert "ueq_pragmatic" in results.metrics and "nasa_tlx_raw" in results.metrics
    assert not any(m in results.metrics for m in ("ueq_1", "tlx_mental", "sus_1"))
    s = results.statistics.set_index(["metric", "effect"])
    assert s.loc[("sus_presence_mean", "mmipn"), "significant"]
    write_report(table, results, tmp_path)
    scored = pd.read_csv(tmp_path / "scored_table.csv")
    assert "sus_presence_count" in scored and "ueq_1" in scored
    text = (tmp_path / "report.md").read_text()
    assert "| sus_presence_count | mmipn |" in text  # The paper's SUS presence effect.
