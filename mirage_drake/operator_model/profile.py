"""OperatorProfile: every parameter of the simulated operator, with units and sources.

A profile is a tree of dataclasses loaded from YAML with Drake's ``yaml_load_typed``. The field
defaults are central values from the literature (the table "The simulated operator: published
figures to start from" in DESIGN.md); the shipped profiles ``novice`` and ``expert``
(``mirage_drake/operator_profiles/*.yaml``) change what the DESIGN says distinguishes them: depth
bias and scatter along the viewing ray, tremor, reaction and verification time, corrective
sub-movements, and how often the operator looks at the gripper instead of the target.

``ParticipantProfile(profile, seed)`` draws one participant of a population around a profile:
each parameter scaled by a seeded log-normal factor.

Where a figure is marked "assumed" no published value was found for this exact setting; the
comment says what it was chosen from.
"""

# No "from __future__ import annotations": yaml_load_typed reads the real field types.

import dataclasses
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
import yaml  # PyYAML, a dependency of Drake's Python package.
from pydrake.common.yaml import yaml_load_typed

from mirage_drake.core.errors import ScenarioError
from mirage_drake.core.yaml_schema import SchemaProblem, join_field_path

PROFILES_PACKAGE = "mirage_drake.operator_profiles"


@dataclass(kw_only=True)
class PerceptionProfile:
    """How the operator judges where the gripper is relative to the target (the parallax).

    Seen from one standing position, the offset between the gripper and the cube splits into
    a part across the line of sight (judged from the image, well) and a part along it (depth,
    judged badly in VR). See ``mirage_drake.operator_model.perception``.
    """

    # Fraction by which the depth interval along the viewing ray is misjudged (perceived / true
    # - 1; negative = compressed), > -0.9. Renner et al., ACM Comput Surv 2013: distances in VR
    # are estimated at about 74% of the true distance on average (-0.26); Napieralski et al.,
    # ACM TAP 2011: the near field is compressed too. Applying the egocentric figure to the
    # gripper-to-cube depth interval is an assumption.
    depth_bias: float = -0.26
    # Std of the depth error along the viewing ray, as a fraction of the viewing distance, >= 0.
    # Derived: a stereo depth threshold is d^2 * dEta / IPD; with dEta = one pixel of a Quest
    # Pro (2.7 arcmin at 22 px/deg), IPD 63 mm and the cubes about 1.26 m from the eyes that
    # is 2.0 cm, 1.6% of the distance. The default takes a little more (judging a gripper in
    # the air against a cube is harder than a threshold task); assumed.
    depth_noise: float = 0.02
    # Fraction (0-1) of that noise's variance that stays fixed within one attempt (a persistent
    # misjudgement of the configuration), the rest is drawn again at every look. Assumed:
    # looks at the same scene agree far better with each other than with the truth.
    depth_noise_persistence: float = 0.8
    # Std of the angular error of the gripper's position across the line of sight (deg), >= 0.
    # Assumed: alignment in the image is limited to a few pixels, and the Quest Pro shows about
    # 22 pixels per degree (1 px = 0.045 deg).
    lateral_noise_deg: float = 0.15


@dataclass(kw_only=True)
class ReachProfile:
    """Minimum-jerk submovements (Flash & Hogan, J Neurosci 1985) and corrections."""

    # Duration of a submovement, Fitts' law in the Shannon form (MacKenzie, HCI 1992):
    # T = fitts_intercept + fitts_slope * log2(1 + D / W), D the hand distance (m) and W the
    # operator's own tolerance in hand space, 2 * correction_threshold / k_m. Assumed
    # constants, typical of 3D selection with tracked controllers in VR; VR reaches are slower
    # than real ones (Spitzley et al.).
    fitts_intercept: float = 0.20  # s, >= 0.
    fitts_slope: float = 0.18  # s/bit, >= 0.
    min_duration: float = 0.15  # s, > 0: the shortest voluntary submovement (assumed).
    # Endpoint scatter, elongated along the movement: extent error exceeds direction error
    # (Gordon, Ghilardi & Ghez, Exp Brain Res 1994). Std of the error along the movement as a
    # fraction of its length (>= 0), and std of the direction error (deg, >= 0). Assumed values
    # of the order they report.
    extent_error: float = 0.07
    direction_error_deg: float = 2.5
    # m, robot frame: the operator corrects while the perceived horizontal misalignment of the
    # TCP above the cube exceeds this, > 0. The 2F-85 opens to 85 mm around a 50 mm cube, so
    # the fingers clear it within +-17.5 mm; operators aim well inside that (assumed).
    correction_threshold: float = 0.008
    max_corrections: int = 3  # Corrective submovements at most per attempt, >= 0 (assumed).
    # s, >= 0: from the end of a submovement to the next look, the visual feedback loop; taken
    # as about a visual reaction time (Woods et al., Front Hum Neurosci 2015: about 230 ms).
    correction_pause: float = 0.25
    # m, > 0: the operator corrects the height only when it seems off by more than this: the
    # vertical grasp does not need it, and the pads clear the cube top by about 2.6 cm at the
    # pre-grasp height (assumed).
    height_tolerance: float = 0.02
    # m above the table top, where the operator brings the TCP (the pinch point) before the
    # vertical grasp, > 0. The 2F-85 pad tips are 4.4 mm past the pinch point, so at 8 cm they
    # clear the top of a 5 cm cube by about 2.6 cm.
    pre_grasp_height: float = 0.08


@dataclass(kw_only=True)
class HandProfile:
    """Where the hand rests and moves comfortably, re-clutching, tremor and drift."""

    # m, the rest position of the right hand from the eyes, in the body's axes [right, up,
    # forward] (the headset frame's x, y, z): elbow bent at about 90 deg, hand at elbow height
    # (assumed, adult anthropometry).
    rest_offset: list[float] = field(default_factory=lambda: [0.20, -0.40, 0.35])
    # m, > 0: the radius around the rest position the hand moves in without strain; beyond it
    # the operator re-clutches. Assumed: about a forearm length (cf. the "consumed endurance"
    # of mid-air arm motion, Hincapie-Ramos et al., CHI 2014).
    comfortable_range: float = 0.30
    # Fraction (0-1) of the range past the rest position, opposite the remaining motion, to
    # which the hand returns while the grip is released (0 = back to rest). Assumed.
    reclutch_backoff: float = 0.5
    # s, >= 0: to release or press the grip and be sure the robot follows (assumed: a button
    # press of 0.1-0.2 s plus confirmation).
    clutch_toggle_time: float = 0.15
    # m, per-axis RMS of physiological tremor while holding a tool: 50-200 um at 8-12 Hz
    # (Riviere et al., EMBC 1997), >= 0.
    tremor_rms: float = 1.0e-4
    tremor_band: list[float] = field(default_factory=lambda: [8.0, 12.0])  # Hz, [low, high].
    # m, per-axis RMS of slow drift below drift_max_frequency (Lakie et al., J Physiol 2015
    # describe drift below 2 Hz; the amplitude, about a millimetre, is assumed), >= 0.
    drift_rms: float = 1.0e-3
    drift_max_frequency: float = 2.0  # Hz, > 0.
    # m, per-axis std of the controller's tracking noise: about 0.04 mm for the Oculus Touch
    # (Shum et al., JMIR Biomed Eng 2019), >= 0.
    tracking_noise: float = 4.0e-5


@dataclass(kw_only=True)
class TimingProfile:
    """Reaction, verification and button timing."""

    # s, >= 0: from a new target to the hand's first move. A simple visual reaction time is
    # about 230 ms (Woods et al., Front Hum Neurosci 2015); the hand starts about 100 ms after
    # the saccade to the target (Land, Mennie & Rusted, Perception 1999; Prablanc et al. 1979);
    # finding the prompted colour among four cubes adds a little (assumed).
    reaction_time: float = 0.35
    # s, >= 0: the operator holds still and checks the alignment before pressing A. The first
    # fixation on an object comes about 0.56 s before the action on it (Land et al. 1999).
    verification_time: float = 0.56
    press_duration: float = 0.15  # s, > 0: how long A is held down (a tap; assumed).
    # s, >= 0: after a grasp returns holding something, before A is pressed to release it.
    release_delay: float = 0.6
    # s, > 0: if no supervised grasp starts this long after a press, the operator looks again.
    grasp_start_timeout: float = 1.0


@dataclass(kw_only=True)
class GazeProfile:
    """Binocular gaze as the headset's eye tracker reports it."""

    # deg, per-axis std of each eye's offset from the fixation point, drawn at every fixation:
    # a mean angular offset of 1.3 * 1.25 = 1.6 deg, the accuracy reported for the Quest Pro
    # centrally (Wei et al., IMX 2023; unverified; Vive Pro Eye 1.1 deg, Schuetz & Fiehler,
    # JEMR 2022), >= 0.
    fixation_offset_deg: float = 1.3
    # deg, per-axis std of the sample-to-sample noise: an RMS-S2S precision of 2 * 0.35 = 0.7
    # deg (same sources), >= 0.
    jitter_deg: float = 0.35
    saccade_rate: float = 2.0  # 1/s, > 0: about 2 saccades/s in manipulation (Land et al. 1999).
    # s, >= 0: from a new target to the saccade onto it, 180-200 ms (Prablanc et al. 1979).
    saccade_latency: float = 0.19
    min_fixation: float = 0.1  # s, > 0: the shortest fixation between saccades (assumed).
    # Probability (0-1) that a saccade during the transport (from the prompt until the hand
    # first stops) goes to the gripper instead of the target. The eyes reach the target first
    # and stay there while the hand travels: experts look at targets and landmarks, almost
    # never at the hand or tool (Johansson et al., J Neurosci 2001); learners pursue the
    # cursor early on (Sailer et al., J Neurosci 2005).
    gripper_glance_probability: float = 0.2
    # Probability (0-1) that a saccade during the final alignment (the looks, corrections and
    # the verification before the press) goes to the gripper: to check an alignment the eyes
    # move between the tool and the target (the "reactive" gaze of Sailer et al. 2005, where
    # gaze shifts to the cursor and back to the target; Land & Hayhoe, Vision Res 2001: the
    # eyes monitor the approach of tool to target). The fractions are assumed. Unset (None):
    # gripper_glance_probability all along, the model of the committed studies (the shipped
    # novice and expert); the *_eyehand profiles set it.
    alignment_glance_probability: float | None = None
    glance_duration: float = 0.3  # s, > 0: how long a glance at the gripper lasts (assumed).


@dataclass(kw_only=True)
class HeadProfile:
    """The head: where the eyes are and how they sway."""

    # m above the floor, > 0: the paper's participants were 169.3 cm tall on average; eye height
    # is about 0.936 of stature (adult anthropometry), 1.58 m, plus about 2 cm of shoe. This is
    # also the reference height of the scenario's camera (0.85 m above a 0.75 m table), so the
    # default operator's eyes are where the camera is.
    eye_height: float = 1.60
    # m, > 0: interpupillary distance, mean about 63 mm, most adults 50-75 mm (Dodgson, SPIE
    # 5291, 2004).
    ipd: float = 0.063
    # m, per-axis RMS of the head's sway while standing (assumed: a few millimetres of quiet
    # standing sway), >= 0.
    sway_rms: float = 0.004
    sway_max_frequency: float = 0.5  # Hz, > 0: the sway's highest frequency (assumed).


@dataclass(kw_only=True)
class StrategyProfile:
    """How the operator deals with a robot that does not do exactly what the hand asked.

    Both are off (0) in every shipped profile: the committed studies ran without them. Each
    comes from the literature on human control, not from a study's outcome, and is swept
    (`mirage sweep --set operator.strategy.adaptation_rate=0,0.1,0.2,0.3`) before any profile
    takes it on.
    """

    # m/s, >= 0: after a stroke the operator waits, beyond correction_pause, until the TCP
    # moves slower than this before it looks again (at most max_wait): the move-and-wait
    # strategy operators adopt when the remote arm lags their hand (Ferrell, IEEE Trans Hum
    # Factors Electron 1965). 0: it looks after correction_pause whatever the TCP does.
    wait_for_still_speed: float = 0.0
    max_wait: float = 2.0  # s, > 0: the longest wait for a still TCP.
    # >= 0, < 1: at each look after a stroke, the share of the difference between the TCP's
    # motion and the motion the operator meant that it learns into its model of the robot (a
    # bias in the robot frame, kept across attempts, the same in every condition): the
    # error-driven, trial-by-trial update of motor adaptation (Thoroughman & Shadmehr, Nature
    # 2000); the fast process of Smith, Ghazizadeh & Shadmehr (PLoS Biol 2006) learns about
    # 0.2 of an error per trial. 0: no adaptation.
    adaptation_rate: float = 0.0


@dataclass(kw_only=True)
class OperatorProfile:
    """Everything the simulated operator does, as named parameters (SI units)."""

    name: str = "typical"  # For logs and reports.
    perception: PerceptionProfile = field(default_factory=PerceptionProfile)
    reach: ReachProfile = field(default_factory=ReachProfile)
    hand: HandProfile = field(default_factory=HandProfile)
    timing: TimingProfile = field(default_factory=TimingProfile)
    gaze: GazeProfile = field(default_factory=GazeProfile)
    head: HeadProfile = field(default_factory=HeadProfile)
    # (The headset's rate is the cell's, not the person's: the scenario's teleop.headset_rate.)
    # Last, so that a participant's draws of the fields above stay what they were.
    strategy: StrategyProfile = field(default_factory=StrategyProfile)


def AvailableOperatorProfiles() -> list[str]:
    """The names of the profiles shipped in ``mirage_drake/operator_profiles``."""
    folder = resources.files(PROFILES_PACKAGE)
    return sorted(
        Path(entry.name).stem for entry in folder.iterdir() if entry.name.endswith(".yaml")
    )


def LoadOperatorProfile(name_or_path: str | Path) -> OperatorProfile:
    """Loads a shipped profile by name (``novice``, ``expert``) or a YAML file by path.

    A file names only the fields it changes; the others keep the ``OperatorProfile`` defaults.

    Raises:
        ScenarioError: The name is neither a shipped profile nor an existing file (the message
            lists the shipped ones), the file is not YAML, a field is unknown or has the wrong
            type (named by its full path), or a value is out of range.
    """
    available = AvailableOperatorProfiles()
    text_name = str(name_or_path)
    if isinstance(name_or_path, str) and name_or_path in available:
        source = resources.files(PROFILES_PACKAGE) / f"{name_or_path}.yaml"
        return LoadOperatorProfileFromText(source.read_text(), source_name=name_or_path)
    path = Path(name_or_path)
    if not path.is_file():
        raise ScenarioError(
            f"Unknown operator profile '{text_name}': not a shipped profile "
            f"({', '.join(available)}) and not an existing YAML file."
        )
    return LoadOperatorProfileFromText(path.read_text(), source_name=str(path))


def LoadOperatorProfileFromText(text: str, *, source_name: str = "<data>") -> OperatorProfile:
    """Loads a profile from YAML text over the defaults (see ``LoadOperatorProfile``).

    A top-level ``base: NAME`` (a shipped profile or a YAML file) takes that profile as the
    defaults instead, so a variant names only what it changes.
    """
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ScenarioError(f"Operator profile {source_name} is not valid YAML: {e}") from e
    moved = [f"{name} moved to {where}" for name, where in MOVED_PROFILE_FIELDS.items()
             if isinstance(document, dict) and name in document]
    if moved:
        raise ScenarioError(f"Operator profile {source_name}: {'; '.join(moved)}. Remove it "
                            "from the profile.")
    defaults = OperatorProfile()
    if isinstance(document, dict) and "base" in document:
        defaults = LoadOperatorProfile(str(document.pop("base")))
        text = yaml.safe_dump(document)
    if document is None or document == {}:
        profile = defaults
    else:
        # Drake's loader does not name the path of an unknown field: check the schema first.
        problem = SchemaProblem(document, OperatorProfile, "")
        if problem:
            raise ScenarioError(f"Invalid operator profile {source_name}: {problem}")
        try:
            profile = yaml_load_typed(schema=OperatorProfile, data=text, defaults=defaults)
        except (RuntimeError, TypeError, ValueError) as e:
            raise ScenarioError(f"Invalid operator profile {source_name}: {e}") from e
    ValidateOperatorProfile(profile, source_name=source_name)
    return profile



def ValidateOperatorProfile(profile: OperatorProfile, *, source_name: str = "profile") -> None:
    """Checks the ranges the field comments give; raises ScenarioError naming the field."""

    def check(ok: bool, path: str, requirement: str) -> None:
        if not ok:
            value = profile
            for part in path.split("."):
                value = getattr(value, part)
            raise ScenarioError(
                f"Invalid operator profile {source_name}: {path} = {value!r}: {requirement}."
            )

    p, r, h = profile.perception, profile.reach, profile.hand
    t, g, head = profile.timing, profile.gaze, profile.head
    check(p.depth_bias > -0.9, "perception.depth_bias", "must be > -0.9")
    check(p.depth_noise >= 0, "perception.depth_noise", "must be >= 0")
    check(
        0 <= p.depth_noise_persistence <= 1,
        "perception.depth_noise_persistence",
        "must be in [0, 1]",
    )
    check(p.lateral_noise_deg >= 0, "perception.lateral_noise_deg", "must be >= 0 deg")
    for name in (
        "fitts_intercept",
        "fitts_slope",
        "extent_error",
        "direction_error_deg",
        "correction_pause",
    ):
        check(getattr(r, name) >= 0, f"reach.{name}", "must be >= 0")
    check(r.min_duration > 0, "reach.min_duration", "must be > 0 s")
    check(r.correction_threshold > 0, "reach.correction_threshold", "must be > 0 m")
    check(r.max_corrections >= 0, "reach.max_corrections", "must be >= 0")
    check(r.height_tolerance > 0, "reach.height_tolerance", "must be > 0 m")
    check(r.pre_grasp_height > 0, "reach.pre_grasp_height", "must be > 0 m")
    check(len(h.rest_offset) == 3, "hand.rest_offset", "needs 3 values [right, up, forward]")
    check(h.comfortable_range > 0, "hand.comfortable_range", "must be > 0 m")
    check(0 <= h.reclutch_backoff <= 1, "hand.reclutch_backoff", "must be in [0, 1]")
    for name in ("clutch_toggle_time", "tremor_rms", "drift_rms", "tracking_noise"):
        check(getattr(h, name) >= 0, f"hand.{name}", "must be >= 0")
    check(
        len(h.tremor_band) == 2 and 0 < h.tremor_band[0] <= h.tremor_band[1],
        "hand.tremor_band",
        "needs [low, high] Hz with 0 < low <= high",
    )
    check(h.drift_max_frequency > 0, "hand.drift_max_frequency", "must be > 0 Hz")
    for name in ("reaction_time", "verification_time", "release_delay"):
        check(getattr(t, name) >= 0, f"timing.{name}", "must be >= 0 s")
    check(t.press_duration > 0, "timing.press_duration", "must be > 0 s")
    check(t.grasp_start_timeout > 0, "timing.grasp_start_timeout", "must be > 0 s")
    for name in ("fixation_offset_deg", "jitter_deg", "saccade_latency"):
        check(getattr(g, name) >= 0, f"gaze.{name}", "must be >= 0")
    for name in ("saccade_rate", "min_fixation", "glance_duration"):
        check(getattr(g, name) > 0, f"gaze.{name}", "must be > 0")
    check(0 <= g.gripper_glance_probability <= 1, "gaze.gripper_glance_probability",
          "must be in [0, 1]")
    check(g.alignment_glance_probability is None or 0 <= g.alignment_glance_probability <= 1,
          "gaze.alignment_glance_probability", "must be in [0, 1] (or unset)")
    check(head.eye_height > 0, "head.eye_height", "must be > 0 m")
    check(0.03 <= head.ipd <= 0.09, "head.ipd", "must be in [0.03, 0.09] m")
    check(head.sway_rms >= 0, "head.sway_rms", "must be >= 0 m")
    check(head.sway_max_frequency > 0, "head.sway_max_frequency", "must be > 0 Hz")
    strategy = profile.strategy
    check(strategy.wait_for_still_speed >= 0, "strategy.wait_for_still_speed",
          "must be >= 0 m/s (0: off)")
    check(strategy.max_wait > 0, "strategy.max_wait", "must be > 0 s")
    check(0 <= strategy.adaptation_rate < 1, "strategy.adaptation_rate",
          "must be in [0, 1) (0: off)")


# Relative spreads (log-normal sigma) that differ from the default one in ParticipantProfile.
PARTICIPANT_SPREADS = {
    "head.ipd": 0.06,  # SD about 3.6 mm around 63 mm (Dodgson 2004).
    "head.eye_height": 0.04,  # The paper's participants: stature SD 6.66 cm of 169.33 cm.
    "hand.tremor_band": 0.05,  # A person's tremor peak moves by about half a hertz (assumed).
    "hand.tracking_noise": 0.0,  # The device's, not the person's.
}
# Fields that left the profile, by the field that followed them: each keeps its draw, so a
# participant drawn before they left is the same person. headset_rate (the device's, never
# varied) moved to the scenario's teleop.headset_rate, the one rate of the cell's headset.
_RETIRED_DRAWS_BEFORE = {"strategy": "headset_rate"}
# Old profile fields and where they went (a file that names one is refused with this).
MOVED_PROFILE_FIELDS = {"headset_rate": "the scenario's teleop.headset_rate (the headset is "
                        "the cell's device, not the operator's)"}
# Ranges a scaled value is clipped to (the valid ranges of ValidateOperatorProfile).
_CLIPS = {
    "perception.depth_bias": (-0.85, np.inf),
    "perception.depth_noise_persistence": (0.0, 1.0),
    "hand.reclutch_backoff": (0.0, 1.0),
    "strategy.adaptation_rate": (0.0, 0.95),
    "gaze.gripper_glance_probability": (0.0, 1.0),
    "gaze.alignment_glance_probability": (0.0, 1.0),
    "head.ipd": (0.03, 0.09),
}


def ParticipantProfile(
    profile: OperatorProfile,
    participant_seed: int,
    *,
    spread: float = 0.15,
    spreads: dict[str, float] | None = None,
) -> OperatorProfile:
    """One participant drawn around ``profile``: every float parameter (and list of floats)
    multiplied by its own log-normal factor exp(N(0, sigma^2)).

    Args:
        profile: The population's central profile.
        participant_seed: The participant; the same seed gives the same participant.
        spread: sigma of the log factor (0.15: about +-15%) for parameters not in ``spreads``.
        spreads: sigma by dotted field path (e.g. ``{"timing.reaction_time": 0.2}``), over
            ``PARTICIPANT_SPREADS``. Integers, strings, booleans and unset (None) values are
            never varied.

    Returns:
        A new profile named ``<name>_p<seed>``, valid (fractions and probabilities clipped).
    """
    sigmas = {**PARTICIPANT_SPREADS, **(spreads or {})}
    rng = np.random.default_rng([int(participant_seed), 0x0BE5])

    def vary(node, path: str):
        values = {}
        for f in dataclasses.fields(node):
            if not path and f.name in _RETIRED_DRAWS_BEFORE:
                rng.standard_normal()  # A field that left the profile keeps its draw.
            value, key = getattr(node, f.name), join_field_path(path, f.name)
            if dataclasses.is_dataclass(value):
                values[f.name] = vary(value, key)
                continue
            if isinstance(value, bool) or not isinstance(value, (float, list)):
                continue
            # One draw per field in a fixed order, even when its sigma is 0, so adding an
            # override for one field does not change the others.
            factor = float(np.exp(sigmas.get(key, spread) * rng.standard_normal()))
            low, high = _CLIPS.get(key, (-np.inf, np.inf))
            if isinstance(value, list):
                values[f.name] = [float(v) * factor for v in value]
            else:
                values[f.name] = float(np.clip(value * factor, low, high))
        return dataclasses.replace(node, **values)

    participant = vary(profile, "")
    participant = dataclasses.replace(participant, name=f"{profile.name}_p{participant_seed}")
    ValidateOperatorProfile(participant, source_name=participant.name)
    return participant
