"""Scores of the paper's three questionnaires, from the answers to their items.

The paper gives each participant NASA-TLX, the UEQ and the Slater-Usoh-Steed presence
questionnaire after every condition. A human-study table carries the answers as item columns
(names below, one row per participant x condition); ``score_questionnaires`` adds the scores as
new columns, which ``mirage analyze`` then analyses like any other metric.

Item columns (see docs/study_analysis.md):

* NASA-TLX (Hart & Staveland 1988; Hart 2006), raw TLX: ``tlx_mental``, ``tlx_physical``,
  ``tlx_temporal``, ``tlx_performance``, ``tlx_effort``, ``tlx_frustration``, each the mark on
  the 21-tick scale counted from the left, 0..20. A subscale is ``5 * mark`` (0..100); the raw
  TLX is the unweighted mean of the six (no pairwise weighting, as in most HCI studies).
  Performance runs from "perfect" (0) to "failure" (100) as printed: like all subscales,
  higher is worse.
* UEQ (Laugwitz, Held & Schrepp 2008): ``ueq_1`` .. ``ueq_26``, the answer 1..7 from left to
  right, items in the official order of the English questionnaire.
* Slater-Usoh-Steed (Usoh, Catena, Arman & Slater 2000): ``sus_1`` .. ``sus_6``, 1..7 with 7
  the high-presence end.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from mirage_drake.core.errors import StudyError

TLX_SUBSCALES = ("mental", "physical", "temporal", "performance", "effort", "frustration")
TLX_ITEMS = tuple(f"tlx_{s}" for s in TLX_SUBSCALES)
UEQ_ITEMS = tuple(f"ueq_{i}" for i in range(1, 27))
SUS_ITEMS = tuple(f"sus_{i}" for i in range(1, 7))
ITEM_COLUMNS = frozenset(TLX_ITEMS + UEQ_ITEMS + SUS_ITEMS)

# The 26 UEQ items in the order of the official English questionnaire (UEQ handbook, Schrepp,
# version 11, 2023, Figure 1 and the UEQ Data Analysis Tool; Laugwitz et al. 2008): the left
# term, the right term, the scale. Half the items start with the positive term; those are
# reversed so that +3 is always the positive end.
UEQ_ITEM_TABLE = (
    ("annoying", "enjoyable", "attractiveness"),            # 1
    ("not understandable", "understandable", "perspicuity"),  # 2
    ("creative", "dull", "novelty"),                         # 3  reversed
    ("easy to learn", "difficult to learn", "perspicuity"),  # 4  reversed
    ("valuable", "inferior", "stimulation"),                 # 5  reversed
    ("boring", "exciting", "stimulation"),                   # 6
    ("not interesting", "interesting", "stimulation"),       # 7
    ("unpredictable", "predictable", "dependability"),       # 8
    ("fast", "slow", "efficiency"),                          # 9  reversed
    ("inventive", "conventional", "novelty"),                # 10 reversed
    ("obstructive", "supportive", "dependability"),          # 11
    ("good", "bad", "attractiveness"),                       # 12 reversed
    ("complicated", "easy", "perspicuity"),                  # 13
    ("unlikable", "pleasing", "attractiveness"),             # 14
    ("usual", "leading edge", "novelty"),                    # 15
    ("unpleasant", "pleasant", "attractiveness"),            # 16
    ("secure", "not secure", "dependability"),               # 17 reversed
    ("motivating", "demotivating", "stimulation"),           # 18 reversed
    ("meets expectations", "does not meet expectations", "dependability"),  # 19 reversed
    ("inefficient", "efficient", "efficiency"),              # 20
    ("clear", "confusing", "perspicuity"),                   # 21 reversed
    ("impractical", "practical", "efficiency"),              # 22
    ("organized", "cluttered", "efficiency"),                # 23 reversed
    ("attractive", "unattractive", "attractiveness"),        # 24 reversed
    ("friendly", "unfriendly", "attractiveness"),            # 25 reversed
    ("conservative", "innovative", "novelty"),               # 26
)
# Items whose positive term is on the left (1-based).
UEQ_REVERSED = frozenset({3, 4, 5, 9, 10, 12, 17, 18, 19, 21, 23, 24, 25})
UEQ_SCALES = ("attractiveness", "perspicuity", "efficiency", "dependability", "stimulation",
              "novelty")
UEQ_PRAGMATIC = ("perspicuity", "efficiency", "dependability")
UEQ_HEDONIC = ("stimulation", "novelty")


def ueq_scale_items(scale: str) -> tuple[int, ...]:
    """The 1-based item numbers of one UEQ scale."""
    return tuple(i + 1 for i, (_, _, s) in enumerate(UEQ_ITEM_TABLE) if s == scale)


def _items(table: pd.DataFrame, columns: tuple[str, ...], low: int, high: int,
           name: str) -> pd.DataFrame | None:
    """The item answers of one questionnaire as floats, or None when the table has none."""
    present = [c for c in columns if c in table.columns]
    if not present:
        return None
    missing = [c for c in columns if c not in table.columns]
    if missing:
        raise StudyError(f"The table has {name} item columns but lacks {', '.join(missing)}. "
                         f"Add them (empty cells are allowed) or remove the {name} columns.")
    items = table[list(columns)].apply(pd.to_numeric, errors="coerce")
    bad = table[list(columns)].notna() & items.isna()
    if bad.any().any():
        column = bad.any().idxmax()
        raise StudyError(f"{name} item {column!r} has a non-numeric answer "
                         f"{table.loc[bad[column], column].iloc[0]!r}; give a number "
                         f"{low}..{high} or leave the cell empty.")
    values = items.to_numpy()
    out_of_range = ~np.isnan(values) & ((values < low) | (values > high)
                                        | (values != np.round(values)))
    if out_of_range.any():
        row, col = np.argwhere(out_of_range)[0]
        hint = " (marks 0..20 on the 21-tick scale; divide 0-100 values by 5)" if (
            name == "NASA-TLX") else ""
        raise StudyError(f"{name} item {columns[col]!r} has {values[row, col]:g}; answers must "
                         f"be whole numbers {low}..{high}{hint}.")
    return items


def score_nasa_tlx(table: pd.DataFrame) -> pd.DataFrame:
    """Raw NASA-TLX: each subscale ``5 * mark`` (0..100), and their unweighted mean."""
    items = _items(table, TLX_ITEMS, 0, 20, "NASA-TLX")
    if items is None:
        return pd.DataFrame(index=table.index)
    scores = pd.DataFrame({f"nasa_tlx_{s}": 5.0 * items[f"tlx_{s}"] for s in TLX_SUBSCALES})
    scores["nasa_tlx_raw"] = scores.mean(axis=1, skipna=False)
    return scores


def score_ueq(table: pd.DataFrame) -> pd.DataFrame:
    """UEQ scale means on -3..+3, pragmatic and hedonic quality, and the overall mean.

    Answers 1..7 become -3..+3 (``answer - 4``), reversed items ``4 - answer``. A scale is the
    mean of its items; pragmatic quality the mean of perspicuity, efficiency and dependability,
    hedonic quality the mean of stimulation and novelty (UEQ handbook); overall, the paper's
    "overall satisfaction", is the mean of all 26 items (the handbook defines no overall score;
    this is the common choice). A participant missing an item gets NaN for its scales.
    """
    items = _items(table, UEQ_ITEMS, 1, 7, "UEQ")
    if items is None:
        return pd.DataFrame(index=table.index)
    coded = pd.DataFrame({i: (4.0 - items[f"ueq_{i}"]) if i in UEQ_REVERSED
                          else (items[f"ueq_{i}"] - 4.0) for i in range(1, 27)})
    scores = pd.DataFrame(index=table.index)
    for scale in UEQ_SCALES:
        scores[f"ueq_{scale}"] = coded[list(ueq_scale_items(scale))].mean(axis=1, skipna=False)
    scores["ueq_pragmatic"] = scores[[f"ueq_{s}" for s in UEQ_PRAGMATIC]].mean(
        axis=1, skipna=False)
    scores["ueq_hedonic"] = scores[[f"ueq_{s}" for s in UEQ_HEDONIC]].mean(axis=1, skipna=False)
    scores["ueq_overall"] = coded.mean(axis=1, skipna=False)
    return scores


def score_sus_presence(table: pd.DataFrame) -> pd.DataFrame:
    """Slater-Usoh-Steed presence: the count of answers 6 or 7 (Usoh et al. 2000), and the mean."""
    items = _items(table, SUS_ITEMS, 1, 7, "SUS presence")
    if items is None:
        return pd.DataFrame(index=table.index)
    complete = items.notna().all(axis=1)
    count = (items >= 6).sum(axis=1).astype(float).where(complete)
    return pd.DataFrame({"sus_presence_count": count,
                         "sus_presence_mean": items.mean(axis=1, skipna=False)})


def score_questionnaires(table: pd.DataFrame) -> tuple[pd.DataFrame, list[str]]:
    """The table with every questionnaire it has items of scored; and the new columns' names."""
    scores = pd.concat([score_nasa_tlx(table), score_ueq(table), score_sus_presence(table)],
                       axis=1)
    clash = [c for c in scores.columns if c in table.columns]
    if clash:
        raise StudyError(f"The table already has columns {', '.join(clash)}, which scoring the "
                         "questionnaire items would overwrite; rename or remove them.")
    return pd.concat([table, scores], axis=1), list(scores.columns)
