"""Environment: what a detector reports of the simulated world (never changes the physics).

Per weather and lighting: box jitter, missed detections (more for small objects at night or in
fog), a detection range, and false-positive clutter drawn mostly as ``light``/``sign`` boxes. On
top of that the *spurious cue*: an episode may show a few persistent hallucinated light/sign
boxes, with a probability that depends on whether the ego is touched in the episode
(``cue_p_risky`` vs ``cue_p_safe`` of :class:`~curve_lab.sim.config.SimConfig`). The cue lives
here, after the physics and after the label, so it can only be a shortcut, never a cause.

Every random number is drawn for all kept steps in a fixed order before any step is rendered,
so rendering fewer steps (``steps``) yields exactly the same frames for the steps rendered.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from curve_core.features import CATEGORIES, CATEGORY_INDEX, Detection, Frame
from curve_lab.sim.camera import Camera, box_corners, occluded_fraction

if TYPE_CHECKING:  # config validates weather names against this module: no import cycle
    from curve_lab.sim.config import SimConfig


@dataclass(frozen=True)
class Weather:
    """Observation parameters of one weather/lighting condition."""

    name: str
    jitter_rel: float  # box-edge noise std, fraction of the box's width/height
    jitter_px: float  # plus this fraction of the image width (resolution-independent)
    miss_rate: float  # probability that a visible object is not detected
    fp_per_frame: float  # mean false-positive boxes per frame (Poisson)
    range_scale: float  # multiplies SimConfig.max_range_m
    small_miss: float  # extra miss probability for boxes lower than SMALL_FRAC of the image

    @property
    def night(self) -> bool:
        return self.name.endswith("_night")


SMALL_FRAC = 0.06  # a box lower than this fraction of the image height counts as small
CLUTTER_CATEGORIES = np.array(
    [CATEGORY_INDEX[c] for c in ("light", "sign", "car", "ped")], dtype=np.int64
)
CLUTTER_P = np.array([0.45, 0.4, 0.1, 0.05])  # false positives are mostly light/sign
_CONDITIONS = {  # jitter_rel, miss, fp per frame, range scale
    "clear": (0.02, 0.02, 0.3, 1.0),
    "cloudy": (0.025, 0.03, 0.4, 1.0),
    "wet_cloudy": (0.03, 0.05, 0.5, 0.95),
    "soft_rain": (0.035, 0.06, 0.6, 0.9),
    "mid_rain": (0.045, 0.09, 0.8, 0.8),
    "hard_rain": (0.06, 0.14, 1.2, 0.65),
    "fog": (0.05, 0.1, 0.6, 0.5),
    "snow": (0.05, 0.1, 0.9, 0.7),
}
_TIME_OF_DAY = {  # added jitter, added miss, added fp, range factor, small-object miss
    "noon": (0.0, 0.0, 0.0, 1.0, 0.0),
    "sunset": (0.005, 0.02, 0.2, 0.95, 0.05),
    "night": (0.01, 0.04, 0.3, 0.7, 0.4),
}


def _weathers() -> dict[str, Weather]:
    out = {}
    for cond, (jit, miss, fp, rng_scale) in _CONDITIONS.items():
        for tod, (d_jit, d_miss, d_fp, tod_scale, small) in _TIME_OF_DAY.items():
            name = f"{cond}_{tod}"
            small_miss = small + (0.2 if cond == "fog" else 0.0)
            out[name] = Weather(
                name,
                jit + d_jit,
                0.0015,
                miss + d_miss,
                fp + d_fp,
                rng_scale * tod_scale,
                small_miss,
            )
    return out


WEATHERS: dict[str, Weather] = _weathers()


@dataclass
class Scene:
    """World geometry of one episode's kept steps, as the camera needs it.

    ``L`` kept steps, ``N`` objects (agents other than the ego, then static objects).
    """

    ego_x: np.ndarray  # (L,) float64
    ego_y: np.ndarray  # (L,)
    ego_heading: np.ndarray  # (L,)
    x: np.ndarray  # (L, N) float64 footprint centres
    y: np.ndarray  # (L, N)
    heading: np.ndarray  # (L, N)
    dims: np.ndarray  # (N, 3) length, width, height
    z0: np.ndarray  # (N,) box bottom above the road
    category: np.ndarray  # (N,) int64 index into CATEGORIES
    track_id: np.ndarray  # (N,) int64
    occluder: np.ndarray  # (N,) bool, opaque objects (vehicles, people)


@dataclass
class Draws:
    """All observation randomness of one episode, drawn up front (see module docstring)."""

    jitter: np.ndarray  # (L, N, 4) standard normal
    miss: np.ndarray  # (L, N) uniform
    score: np.ndarray  # (L, N) standard normal
    fp_count: np.ndarray  # (L,) Poisson counts
    fp_attr: np.ndarray  # (sum fp_count, 5) uniform: category, x, y, size, score
    cue_boxes: np.ndarray  # (K, 4) persistent clutter boxes, normalised
    cue_category: np.ndarray  # (K,) int64
    cue_score: np.ndarray  # (K,) detector confidence of each clutter object
    cue_present: np.ndarray  # (L, K) bool
    cue_jitter: np.ndarray  # (L, K, 4) standard normal


def draw(
    rng: np.random.Generator, steps: int, objects: int, weather: Weather, cue: bool, cfg: SimConfig
) -> Draws:
    """Draw every random number the observation of one episode needs."""
    jitter = rng.standard_normal((steps, objects, 4))
    miss = rng.random((steps, objects))
    score = rng.standard_normal((steps, objects))
    fp_count = rng.poisson(weather.fp_per_frame, size=steps)
    fp_attr = rng.random((int(fp_count.sum()), 5))
    k = int(np.rint(rng.uniform(*cfg.cue_objects))) if cue else 0
    # Persistent clutter: small light/sign-shaped boxes in the upper part of the image.
    cx, cy = rng.uniform(0.05, 0.95, k), rng.uniform(0.08, 0.5, k)
    cue_category = np.where(rng.random(k) < 0.5, CATEGORY_INDEX["light"], CATEGORY_INDEX["sign"])
    h = rng.uniform(0.03, 0.09, k)
    aspect = np.where(cue_category == CATEGORY_INDEX["light"], 0.4, 1.0)
    w = aspect * h * cfg.image_height / cfg.image_width
    cue_boxes = np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=-1)
    cue_score = rng.uniform(0.3, 0.75, k)
    cue_present = rng.random((steps, k)) < cfg.cue_presence
    cue_jitter = rng.standard_normal((steps, k, 4))
    return Draws(
        jitter,
        miss,
        score,
        fp_count,
        fp_attr,
        cue_boxes,
        cue_category,
        cue_score,
        cue_present,
        cue_jitter,
    )


def _clutter_boxes(attr: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """False-positive boxes ``(F, 4)`` and categories ``(F,)`` from uniform attributes."""
    cat = CLUTTER_CATEGORIES[np.searchsorted(np.cumsum(CLUTTER_P), attr[:, 0] * 0.999999)]
    low = (cat == CATEGORY_INDEX["car"]) | (cat == CATEGORY_INDEX["ped"])
    cx = attr[:, 1] * width
    cy = np.where(low, 0.45 + 0.25 * attr[:, 2], 0.05 + 0.5 * attr[:, 2]) * height
    h = (0.02 + 0.07 * attr[:, 3]) * height
    aspect = np.select(
        [
            cat == CATEGORY_INDEX["light"],
            cat == CATEGORY_INDEX["sign"],
            cat == CATEGORY_INDEX["car"],
        ],
        [0.4, 1.0, 1.5],
        0.45,
    )
    w = aspect * h
    return np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=-1), cat


def _quantise(boxes: np.ndarray, width: int, height: int) -> np.ndarray:
    """Clip to the image and round each edge to a whole pixel."""
    size = np.array([width, height, width, height], dtype=np.float64)
    return np.rint(np.clip(boxes, 0.0, size))


def observe(
    scene: Scene,
    camera: Camera,
    weather: Weather,
    draws: Draws,
    steps: np.ndarray,
    cfg: SimConfig,
) -> list[Frame]:
    """Render the kept steps ``steps`` of one episode into detector frames.

    Args:
        scene (Scene): the episode's world geometry for all ``L`` kept steps.
        camera (Camera): the ego's camera (resolution, mount).
        weather (Weather): observation parameters.
        draws (Draws): the episode's observation randomness (:func:`draw`).
        steps (np.ndarray): ``(S,)`` int kept-step indices to render.
        cfg (SimConfig): domain knobs (range, occlusion, minimum box, cap, dt).

    Returns:
        One :class:`~curve_core.features.Frame` per entry of ``steps``, ``frame_index`` = step,
        ``timestamp = step * dt``; boxes whole pixels inside the image, ``xL <= xR``, ``yT <= yB``.
    """
    W, H = camera.width, camera.height
    steps = np.asarray(steps, dtype=np.int64)
    cols, boxes, visible = _true_boxes(scene, camera, weather, steps, cfg)
    # Detector noise: edge jitter, then whole pixels; tiny boxes vanish, some are missed.
    wh = np.concatenate([boxes[..., 2:] - boxes[..., :2]] * 2, axis=-1)  # (S, N', 4): w h w h
    sigma = weather.jitter_rel * wh + weather.jitter_px * W
    noisy = _quantise(boxes + sigma * draws.jitter[steps][:, cols], W, H)
    noisy[..., 2:] = np.maximum(noisy[..., 2:], noisy[..., :2])
    box_w, box_h = noisy[..., 2] - noisy[..., 0], noisy[..., 3] - noisy[..., 1]
    visible &= (box_w >= cfg.min_box_px) & (box_h >= cfg.min_box_px)
    small = box_h < SMALL_FRAC * H
    visible &= draws.miss[steps][:, cols] >= weather.miss_rate + weather.small_miss * small
    score = 0.92 - 0.3 * np.exp(-box_h / (0.1 * H)) - weather.miss_rate
    score = np.clip(score + 0.05 * draws.score[steps][:, cols], 0.05, 0.99)

    fp_start = np.concatenate([[0], np.cumsum(draws.fp_count)])
    fp_boxes, fp_cat = _clutter_boxes(draws.fp_attr, W, H)
    fp_boxes = _quantise(fp_boxes, W, H)
    fp_score = 0.25 + 0.45 * draws.fp_attr[:, 4] if len(draws.fp_attr) else np.zeros(0)
    cue_size = np.array([W, H, W, H], dtype=np.float64)
    frames = []
    for i, k in enumerate(steps.tolist()):
        idx = np.flatnonzero(visible[i])
        cats = scene.category[cols[idx]]
        b = noisy[i, idx]
        sc = score[i, idx]
        ids = scene.track_id[cols[idx]]
        lo, hi = fp_start[k], fp_start[k + 1]
        cue_idx = np.flatnonzero(draws.cue_present[k])
        cue_b = draws.cue_boxes[cue_idx] * cue_size + 0.003 * W * draws.cue_jitter[k, cue_idx]
        parts = [
            (b, cats, sc, ids),
            (fp_boxes[lo:hi], fp_cat[lo:hi], fp_score[lo:hi], 20000 + np.arange(lo, hi)),
            (
                _quantise(cue_b, W, H),
                draws.cue_category[cue_idx],
                draws.cue_score[cue_idx],
                10000 + cue_idx,
            ),
        ]
        frames.append(_frame(parts, W, H, k, cfg))
    return frames


def _true_boxes(
    scene: Scene, camera: Camera, weather: Weather, steps: np.ndarray, cfg: SimConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Noise-free image boxes of the objects in view at ``steps``, after range and occlusion.

    Returns ``(cols, boxes, visible)``: ``(N',)`` indices of the objects considered (a cheap
    frustum cull), ``(S, N', 4)`` float boxes and ``(S, N')`` bool visibility.
    """
    max_range = cfg.max_range_m * weather.range_scale
    cols = _maybe_visible(scene, camera, steps, max_range)
    x, y, heading = (a[steps][:, cols] for a in (scene.x, scene.y, scene.heading))  # (S, N')
    dims = scene.dims[cols]
    corners = box_corners(x, y, heading, dims[:, 0], dims[:, 1], dims[:, 2], scene.z0[cols])
    ego_pose = (scene.ego_x[steps, None], scene.ego_y[steps, None], scene.ego_heading[steps, None])
    cam = camera.to_camera(corners, *ego_pose)  # (S, N', 8, 3)
    boxes, visible, depth = camera.boxes(cam)  # (S, N', 4), (S, N'), (S, N')
    visible &= depth <= max_range
    hidden = occluded_fraction(boxes, visible, depth, scene.occluder[cols])
    return cols, boxes, visible & (hidden <= cfg.occlusion_drop)


def _maybe_visible(scene: Scene, camera: Camera, steps: np.ndarray, max_range: float) -> np.ndarray:
    """Indices of objects whose bounding sphere meets the view frustum at some rendered step.

    A conservative cull (a cone of the image's half-diagonal angle) that only saves work: the
    exact test is :meth:`Camera.boxes`.
    """
    x, y = scene.x[steps], scene.y[steps]  # (S, N)
    z = np.broadcast_to(scene.z0 + 0.5 * scene.dims[:, 2], x.shape)
    centre = np.stack([x, y, z], axis=-1)
    cam = camera.to_camera(
        centre[:, :, None, :],
        scene.ego_x[steps, None],
        scene.ego_y[steps, None],
        scene.ego_heading[steps, None],
    )[:, :, 0]  # (S, N, 3)
    radius = 0.5 * np.linalg.norm(scene.dims, axis=1)  # (N,)
    tan_diag = np.hypot(camera.width, camera.height) / (2 * camera.focal_px)
    z = cam[..., 2]
    lateral = np.hypot(cam[..., 0], cam[..., 1])
    ok = (z > -radius) & (z < max_range + radius) & (lateral <= (z + radius) * tan_diag + radius)
    return np.flatnonzero(ok.any(axis=0))


def _frame(parts: list[tuple], width: int, height: int, step: int, cfg: SimConfig) -> Frame:
    boxes = np.concatenate([p[0].reshape(-1, 4) for p in parts])
    cats = np.concatenate([p[1] for p in parts]).astype(np.int64)
    scores = np.concatenate([p[2] for p in parts])
    ids = np.concatenate([p[3] for p in parts]).astype(np.int64)
    keep = (boxes[:, 2] - boxes[:, 0] >= cfg.min_box_px) & (
        boxes[:, 3] - boxes[:, 1] >= cfg.min_box_px
    )
    order = np.flatnonzero(keep)
    order = order[np.argsort(-scores[order], kind="stable")][: cfg.max_detections]
    dets = [
        Detection(CATEGORIES[c], (b[0], b[1], b[2], b[3]), t, round(s, 3))
        for c, b, t, s in zip(
            cats[order].tolist(),
            boxes[order].tolist(),
            ids[order].tolist(),
            scores[order].tolist(),
            strict=True,
        )
    ]
    return Frame(width, height, dets, frame_index=step, timestamp=round(step * cfg.dt, 6))
