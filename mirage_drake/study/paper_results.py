"""The effects the MIRAGE paper reports (Results section), as data to compare a study with.

Each entry keeps the paper's wording. ``p`` is the exact p value where the paper gives one,
else None with ``p_bound`` the bound it gives ("<.01"). ``direction`` is +1 when the factor
raised the metric, -1 when it lowered it, None where the paper does not say (non-significant
effects). Metrics use this package's column names; the paper's name is in ``paper_metric``.

Notes on the text: perfect blocks are reported as F(1,15) = 19.14, p < .05, although that F
gives p < .001; the bound is kept as printed. The SUS eta squared .86 is kept as printed too.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PaperEffect:
    """One effect of one metric as the paper reports it."""

    metric: str
    paper_metric: str
    effect: str  # "va", "mmipn" or "va:mmipn"
    significant: bool
    F: float | None = None
    p: float | None = None
    p_bound: str | None = None
    eta2: float | None = None
    direction: int | None = None
    wording: str = ""


def _e(metric, paper_metric, effect, significant, F=None, p=None, p_bound=None, eta2=None,
       direction=None, wording=""):
    return PaperEffect(metric, paper_metric, effect, significant, F, p, p_bound, eta2, direction,
                       wording)


PAPER_EFFECTS: tuple[PaperEffect, ...] = (
    # Task completion and grasp success rate.
    _e("successes", "successful grasp count", "mmipn", True, 12.31, None, "<.01", .151, +1,
       "MMIPN significantly increased the successful grasp count"),
    _e("successes", "successful grasp count", "va", False, p=.680),
    _e("successes", "successful grasp count", "va:mmipn", False, p=.584),
    _e("success_rate", "grasp success rate", "mmipn", True, 9.63, None, "<.01", .151, +1,
       "significantly higher grasp success rate with the assistance of MMIPN"),
    _e("perfect_blocks", "perfect blocks", "mmipn", True, 19.14, None, "<.05", .064, +1,
       "MMIPN significantly increased the occurrence of Perfect Blocks"),
    _e("perfect_blocks", "perfect blocks", "va", False, p=.349),
    _e("perfect_blocks", "perfect blocks", "va:mmipn", False, p=.066,
       wording="approached but did not reach significance"),
    _e("bad_blocks", "bad blocks", "mmipn", True, 8.27, None, "<.01", .134, -1,
       "the absence of MMIPN significantly increased the frequency of Bad Blocks"),
    _e("bad_blocks", "bad blocks", "va", False, p=.901),
    _e("bad_blocks", "bad blocks", "va:mmipn", False, p=.901),
    # Temporal efficiency.
    _e("mean_grasp_time_s", "mean grasp time", "va", True, 8.91, None, "<.01", .026, -1,
       "VA assistance significantly reduced the mean grasp time"),
    _e("mean_grasp_time_s", "mean grasp time", "mmipn", True, 25.50, None, "<.001", .221, -1,
       "MMIPN assistance significantly reduced the mean grasp time"),
    _e("mean_grasp_time_s", "mean grasp time", "va:mmipn", False, p=.62),
    _e("mean_block_time_s", "mean block completion time", "va", False, p=.51),
    _e("mean_block_time_s", "mean block completion time", "mmipn", False, p=.20),
    # Movement performance.
    _e("hand_path_length_m", "total movement distance", "va", True, 4.66, None, "<.05", .024,
       -1, "with the assistance of VA, the total movement distance was significantly reduced"),
    _e("hand_path_length_m", "total movement distance", "mmipn", False, p=.30),
    _e("hand_path_length_m", "total movement distance", "va:mmipn", False, p=.46),
    _e("distance_per_success_m", "movement efficiency (distance per successful grasp)", "va",
       True, 5.02, None, "<.05", .022, -1, "movement efficiency improved by VA"),
    _e("distance_per_success_m", "movement efficiency (distance per successful grasp)",
       "mmipn", False, p=.06, wording="approached significance"),
    _e("distance_per_success_m", "movement efficiency (distance per successful grasp)",
       "va:mmipn", False, p=.92),
    _e("hand_speed_m_s", "movement velocity", "va", True, 7.71, None, "<.05", .038, +1,
       "movement velocity also showed a significant increase under VA support"),
    _e("hand_speed_m_s", "movement velocity", "mmipn", False, p=.47),
    _e("hand_speed_m_s", "movement velocity", "va:mmipn", False, p=.359),
    # NASA-TLX: no effects.
    *(_e(f"nasa_tlx_{s}", f"NASA-TLX {s} demand" if s in ("mental", "physical", "temporal")
         else f"NASA-TLX {s}", factor, False, F, p)
      for s, factor, F, p in (
          ("mental", "va", .41, .53), ("physical", "va", .006, .94),
          ("temporal", "va", .90, .36), ("performance", "va", .91, .36),
          ("effort", "va", .19, .66), ("frustration", "va", .08, .77),
          ("mental", "mmipn", .39, .54), ("physical", "mmipn", 1.25, .28),
          ("temporal", "mmipn", .003, .96), ("performance", "mmipn", .029, .867),
          ("effort", "mmipn", 3.01, .103), ("frustration", "mmipn", .30, .58))),
    # UEQ: no effects.
    _e("ueq_pragmatic", "UEQ pragmatic quality", "va", False, .36, .559),
    _e("ueq_pragmatic", "UEQ pragmatic quality", "mmipn", False, .30, .589),
    _e("ueq_hedonic", "UEQ hedonic quality", "va", False, .06, .814),
    _e("ueq_hedonic", "UEQ hedonic quality", "mmipn", False, 2.97, .105,
       wording="a better mean value with MMIPN, but not significant"),
    _e("ueq_overall", "UEQ overall satisfaction", "va", False, .48, .497),
    _e("ueq_overall", "UEQ overall satisfaction", "mmipn", False, 2.56, .130,
       wording="a better mean value with MMIPN, but not significant"),
    # Slater-Usoh-Steed presence.
    _e("sus_presence_count", "SUS presence", "mmipn", True, 5.94, None, "<.05", .86, +1,
       "the assistance of MMIPN has a significant impact on presence"),
    _e("sus_presence_count", "SUS presence", "va", False, .38, .54),
    _e("sus_presence_count", "SUS presence", "va:mmipn", False, .59, .45),
)


def paper_effect(metric: str, effect: str) -> PaperEffect | None:
    """The paper's report of one metric's effect, or None where it reports none."""
    for e in PAPER_EFFECTS:
        if e.metric == metric and e.effect == effect:
            return e
    return None
