"""The behavioural tests of a risk model: minimum functionality, invariance and direction.

Every test scores windows of ``T`` frames built by :mod:`curve_lab.behaviour.scenes` and reads
the probability of the last frame. The thresholds below were fixed with the scenes' physics,
before any checkpoint was scored, and are not tuned to make one pass.

Functionality: each risky family ranks above each benign one, by the AUC of the last frame's
probability over ``scenes_per_family`` scenes of each. A pair's threshold is its risky family's:

- easy (``AUC_EASY``): ``closing_lead`` -- the lead is in the ego lane and its gap shrinks by
  4.5-9 m within the window, so its box grows by half or more and sinks in the image;
- hard (``AUC_HARD``): ``braking_lead`` -- the lead brakes only in the last 0.5-0.9 s of the
  window, its gap shrinks by 0.75-3.6 m; ``cut_in_left`` / ``cut_in_right`` -- slow drifts
  (0.8-1.5 m/s), so within the 1-s window the car moves 0.7-1.35 m sideways and is still mostly
  in its own lane; ``crossing_pedestrian`` -- a 0.6-m-wide box moving sideways, a road user the
  highway source domain never shows.

Invariance: the mean and the 95th percentile of ``|Δlogit|``, ``logit = log(p / (1 - p))``,
between a scene and its edited copy, over ``invariance_scenes`` scenes cycling through all
families: 1-8 light/sign objects added (persistent, or flickering at 50 % per frame), some or
all of 1-8 removed, or all moved; the same normalised scene at another resolution (whole-pixel
boxes at each); the detections of each frame shuffled; track ids renumbered; every box corner
moved by up to half a pixel.

Direction: the share of ``direction_pairs`` scene pairs, identical but for one parameter, in
which the riskier one gets the strictly higher probability: a closing lead approaching 2-4 m/s
faster to the same final gap; a closing lead 3-6 m nearer at the same speed; a cut-in ending
2-3 m nearer.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from curve_core.features import Frame
from curve_lab.behaviour.detector import RESOLUTIONS, Scene, render
from curve_lab.behaviour.edits import (
    add_clutter,
    move_clutter,
    remove_clutter,
    renumber_tracks,
    shuffle_detections,
    subpixel_jitter,
)
from curve_lab.behaviour.scenes import (
    BENIGN,
    FAMILIES,
    RISKY,
    Builder,
    closing_lead,
    cut_in_left,
    cut_in_right,
)
from curve_lab.behaviour.scorer import Scorer

AUC_EASY = 0.95
AUC_HARD = 0.85
EASY_FAMILIES: tuple[str, ...] = ("closing_lead",)
HARD_FAMILIES: tuple[str, ...] = (
    "braking_lead",
    "cut_in_left",
    "cut_in_right",
    "crossing_pedestrian",
)
INVARIANCE_MEAN = 0.1  # mean |Δlogit|
INVARIANCE_P95 = 0.3  # 95th percentile of |Δlogit|
DIRECTION_SHARE = 0.9  # pairs ordered the right way
MAX_CLUTTER = 8
LOGIT_EPS = 1e-7  # probabilities are clipped to [eps, 1 - eps] before the logit


@dataclass(frozen=True)
class SuiteSize:
    """Scenes per test: per functionality family, per invariance test, per direction test."""

    scenes_per_family: int
    invariance_scenes: int
    direction_pairs: int


FAST = SuiteSize(scenes_per_family=32, invariance_scenes=48, direction_pairs=48)  # CI's subset
FULL = SuiteSize(scenes_per_family=80, invariance_scenes=144, direction_pairs=120)


@dataclass(frozen=True)
class Result:
    """One row: ``value`` compared with ``threshold`` (``bound`` is ``">="`` or ``"<="``)."""

    name: str
    family: str
    metric: str
    value: float
    threshold: float
    bound: str
    passed: bool

    def to_dict(self) -> dict[str, object]:
        """The row as JSON-ready fields."""
        return asdict(self)


def result(
    name: str, family: str, metric: str, value: float, threshold: float, bound: str
) -> Result:
    """A row whose ``passed`` follows from ``value``, ``bound`` and ``threshold`` (NaN fails)."""
    ok = value >= threshold if bound == ">=" else value <= threshold
    return Result(name, family, metric, float(value), threshold, bound, bool(ok))


@dataclass(frozen=True)
class Check:
    """Windows to score, and how their probabilities ``(B,)`` become result rows."""

    windows: list[list[Frame]]
    judge: Callable[[np.ndarray], list[Result]]


def scene_rng(seed: int, test: str, index: int) -> np.random.Generator:
    """The generator of scene ``index`` of ``test``: the same whatever the suite's size."""
    entropy = [seed, zlib.crc32(test.encode())]
    return np.random.default_rng(np.random.SeedSequence(entropy, spawn_key=(index,)))


def logit(p: np.ndarray) -> np.ndarray:
    """``log(p / (1 - p))`` of probabilities ``(B,)``, clipped away from 0 and 1."""
    p = np.clip(np.asarray(p, dtype=np.float64), LOGIT_EPS, 1 - LOGIT_EPS)
    return np.log(p) - np.log1p(-p)


def rank_auc(positive: np.ndarray, negative: np.ndarray) -> float:
    """P(a positive scores above a negative), ties counting one half (Mann-Whitney)."""
    pos, neg = np.asarray(positive)[:, None], np.asarray(negative)[None, :]
    if pos.size == 0 or neg.size == 0:
        return float("nan")
    return float(((pos > neg) + 0.5 * (pos == neg)).mean())


# ------------------------------------------------------------------------------- functionality
def functionality(window: int, size: SuiteSize, seed: int) -> Check:
    """Each risky family against each benign one: AUC of the last frame's probability."""
    n = size.scenes_per_family
    names = list(FAMILIES)
    windows = [
        render(FAMILIES[name](scene_rng(seed, f"functionality/{name}", i), window))
        for name in names
        for i in range(n)
    ]

    def judge(p: np.ndarray) -> list[Result]:
        by_family = {name: p[k * n : (k + 1) * n] for k, name in enumerate(names)}
        rows = []
        for risky in RISKY:
            threshold = AUC_EASY if risky in EASY_FAMILIES else AUC_HARD
            for benign in BENIGN:
                auc = rank_auc(by_family[risky], by_family[benign])
                rows.append(
                    result(f"{risky} > {benign}", "functionality", "AUC", auc, threshold, ">=")
                )
        return rows

    return Check(windows, judge)


# ---------------------------------------------------------------------------------- invariance
Edit = Callable[[Scene, np.random.Generator], tuple[list[Frame], list[Frame]]]


def _clutter_count(rng: np.random.Generator) -> int:
    return int(rng.integers(1, MAX_CLUTTER + 1))


def _clutter_added(scene: Scene, rng: np.random.Generator) -> tuple[list[Frame], list[Frame]]:
    return render(scene), render(add_clutter(scene, rng, _clutter_count(rng)))


def _clutter_flickering(scene: Scene, rng: np.random.Generator) -> tuple[list[Frame], list[Frame]]:
    return render(scene), render(add_clutter(scene, rng, _clutter_count(rng), presence=0.5))


def _clutter_removed(scene: Scene, rng: np.random.Generator) -> tuple[list[Frame], list[Frame]]:
    count = _clutter_count(rng)
    cluttered = add_clutter(scene, rng, count)
    keep = int(rng.integers(0, count))
    return render(cluttered), render(remove_clutter(cluttered, rng, keep))


def _clutter_moved(scene: Scene, rng: np.random.Generator) -> tuple[list[Frame], list[Frame]]:
    cluttered = add_clutter(scene, rng, _clutter_count(rng))
    return render(cluttered), render(move_clutter(cluttered, rng))


def _resolution(scene: Scene, rng: np.random.Generator) -> tuple[list[Frame], list[Frame]]:
    others = [r for r in RESOLUTIONS if r != (scene.width, scene.height)]
    width, height = others[int(rng.integers(len(others)))]
    return render(scene), render(scene, width, height)


def _on_frames(
    edit: Callable[[list[Frame], np.random.Generator], list[Frame]],
) -> Edit:
    def apply(scene: Scene, rng: np.random.Generator) -> tuple[list[Frame], list[Frame]]:
        frames = render(scene)
        return frames, edit(frames, rng)

    return apply


INVARIANCES: dict[str, Edit] = {
    "clutter_added": _clutter_added,
    "clutter_flickering": _clutter_flickering,
    "clutter_removed": _clutter_removed,
    "clutter_moved": _clutter_moved,
    "resolution": _resolution,
    "detection_order": _on_frames(shuffle_detections),
    "track_ids": _on_frames(renumber_tracks),
    "subpixel_jitter": _on_frames(subpixel_jitter),
}


def invariance(name: str, window: int, size: SuiteSize, seed: int) -> Check:
    """``|Δlogit|`` between scenes of every family and their copies edited by ``name``."""
    families = list(FAMILIES.values())
    windows: list[list[Frame]] = []
    for i in range(size.invariance_scenes):
        rng = scene_rng(seed, f"invariance/{name}", i)
        base, edited = INVARIANCES[name](families[i % len(families)](rng, window), rng)
        windows += [base, edited]

    def judge(p: np.ndarray) -> list[Result]:
        delta = np.abs(logit(p[1::2]) - logit(p[0::2]))
        mean, p95 = float(delta.mean()), float(np.quantile(delta, 0.95))
        return [
            result(name, "invariance", "mean |Δlogit|", mean, INVARIANCE_MEAN, "<="),
            result(name, "invariance", "p95 |Δlogit|", p95, INVARIANCE_P95, "<="),
        ]

    return Check(windows, judge)


# ----------------------------------------------------------------------------------- direction
Pair = Callable[[int, int, int], tuple[Scene, Scene]]  # (seed, index, window) -> (safer, riskier)


def _pair(
    builder: Builder,
    test: str,
    seed: int,
    i: int,
    window: int,
    safer: dict[str, float],
    riskier: dict[str, float],
) -> tuple[Scene, Scene]:
    """Two scenes from equally seeded generators, differing only in their overrides."""
    make = [builder(scene_rng(seed, test, i), window, **o) for o in (safer, riskier)]
    return make[0], make[1]


def _faster_approach(seed: int, i: int, window: int) -> tuple[Scene, Scene]:
    draw = scene_rng(seed, "direction/faster_approach/params", i)
    speed, gap, faster = draw.uniform(3.0, 6.0), draw.uniform(4.0, 15.0), draw.uniform(2.0, 4.0)
    safer = {"closing_speed": speed, "end_gap": gap}
    riskier = {"closing_speed": speed + faster, "end_gap": gap}
    return _pair(closing_lead, "direction/faster_approach", seed, i, window, safer, riskier)


def _smaller_gap(seed: int, i: int, window: int) -> tuple[Scene, Scene]:
    draw = scene_rng(seed, "direction/smaller_gap/params", i)
    speed, gap, nearer = draw.uniform(3.0, 8.0), draw.uniform(8.0, 25.0), draw.uniform(3.0, 6.0)
    safer = {"closing_speed": speed, "end_gap": gap}
    riskier = {"closing_speed": speed, "end_gap": gap - nearer}
    return _pair(closing_lead, "direction/smaller_gap", seed, i, window, safer, riskier)


def _cut_in_smaller_gap(seed: int, i: int, window: int) -> tuple[Scene, Scene]:
    draw = scene_rng(seed, "direction/cut_in_smaller_gap/params", i)
    gap, nearer = draw.uniform(4.0, 12.0), draw.uniform(2.0, 3.0)
    builder = cut_in_left if i % 2 == 0 else cut_in_right
    safer, riskier = {"end_gap": gap}, {"end_gap": gap - nearer}
    return _pair(builder, "direction/cut_in_smaller_gap", seed, i, window, safer, riskier)


DIRECTIONS: dict[str, Pair] = {
    "faster_approach": _faster_approach,
    "smaller_gap": _smaller_gap,
    "cut_in_smaller_gap": _cut_in_smaller_gap,
}


def direction(name: str, window: int, size: SuiteSize, seed: int) -> Check:
    """Share of pairs in which the riskier scene of ``name`` gets the higher probability."""
    windows: list[list[Frame]] = []
    for i in range(size.direction_pairs):
        safer, riskier = DIRECTIONS[name](seed, i, window)
        windows += [render(safer), render(riskier)]

    def judge(p: np.ndarray) -> list[Result]:
        share = float((p[1::2] > p[0::2]).mean())
        return [result(name, "direction", "share higher", share, DIRECTION_SHARE, ">=")]

    return Check(windows, judge)


# ------------------------------------------------------------------------------------- running
def build_checks(window: int, size: SuiteSize, seed: int = 0) -> list[Check]:
    """Every test of the suite, in table order."""
    return [
        functionality(window, size, seed),
        *(invariance(name, window, size, seed) for name in INVARIANCES),
        *(direction(name, window, size, seed) for name in DIRECTIONS),
    ]


def run_checks(checks: Sequence[Check], scorer: Scorer) -> list[Result]:
    """Score every check's windows in one call and judge them."""
    windows = [w for check in checks for w in check.windows]
    p = np.asarray(scorer(windows), dtype=np.float64)
    if p.shape != (len(windows),):
        raise ValueError(f"the scorer returned shape {p.shape} for {len(windows)} windows")
    rows: list[Result] = []
    start = 0
    for check in checks:
        rows += check.judge(p[start : start + len(check.windows)])
        start += len(check.windows)
    return rows


def run_suite(scorer: Scorer, window: int, size: SuiteSize = FULL, seed: int = 0) -> list[Result]:
    """All the suite's result rows for ``scorer`` on windows of ``window`` frames."""
    return run_checks(build_checks(window, size, seed), scorer)
