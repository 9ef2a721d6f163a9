"""A hand-built risk rule that reads the scenes' physics back from the boxes (a test scorer).

Each road user's distance comes from its box's bottom edge (the camera's ground plane), its
lateral offset from the box's outer edge; weighted linear fits over the window give its closing
and lateral speeds. Its urgency is the inverse of its time to reach the ego's bumper,
discounted by how far beside the ego it will then pass; the window's risk is a logistic of the
highest urgency. Its constants are physical quantities or round numbers.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from curve_core.features import Frame
from curve_lab.behaviour.camera import Camera
from curve_lab.behaviour.detector import DT
from curve_lab.behaviour.edits import CLUTTER_CATEGORIES
from curve_lab.behaviour.scenes import BONNET_M, CAR, PED

HALF_EGO_M = CAR[1] / 2
HALF_WIDTH_M = {"car": CAR[1] / 2, "ped": PED[1] / 2}
SLOPE = 1.0  # logit per unit of urgency (1/s)
OFFSET = 0.5  # the urgency at which the risk is one half
FLOOR = -5.0
MIN_GAP_M = 0.3
TRUSTED_M = 20.0  # distances up to this are read well at every resolution
MAX_CONTACT_S = 3.0  # lateral motion is extrapolated at most this far
MISS_SCALE_M = 0.2  # an object passing this far beside the ego counts 1 / (1 + e) as much
EDGE = 0.02  # a box this close to the image border may be cut by it (jitter included)
EDGE_RAMP = 0.03
NEAR_URGENCY = 5.0  # an object ahead whose box the image's bottom cuts is 0.2 s away


def ground_distance(bottom: np.ndarray, camera: Camera) -> np.ndarray:
    """Forward distance ``(M,)`` of road points seen at normalised image rows ``bottom (M,)``."""
    pitch = math.radians(camera.pitch_deg)
    k = (bottom - 0.5) / (camera.focal_w * camera.aspect)
    below = np.maximum(k * math.cos(pitch) + math.sin(pitch), 1e-3)
    return camera.height_m * (math.cos(pitch) - k * math.sin(pitch)) / below


def object_score(
    times: np.ndarray, boxes: np.ndarray, weight: np.ndarray, half_width: float, camera: Camera
) -> float:
    """Urgency (1/s) of one object seen at ``times (F,)`` with normalised boxes ``(F, 4)``
    trusted as ``weight (F,)``: the inverse of its time to reach the ego's bumper, discounted
    by how far beside the ego it will pass."""
    distance = ground_distance(boxes[:, 3], camera)
    pitch = math.radians(camera.pitch_deg)
    depth = distance * math.cos(pitch) + camera.height_m * math.sin(pitch)
    to_lateral = depth / camera.focal_w
    left, right = (boxes[:, 0] - 0.5) * to_lateral, (boxes[:, 2] - 0.5) * to_lateral
    straddles = (left < 0) & (right > 0)
    centre = np.where(
        straddles,
        (left + right) / 2,
        np.where(right <= 0, left + half_width, right - half_width),
    )
    t = times - times[-1]
    # The image measures 1/distance with constant noise: the distance's error grows as its square.
    fit = np.polyfit(t, distance, 1, w=weight / distance**2)
    lateral = np.polyfit(t, centre, 1, w=weight)
    near, closing = max(fit[1], BONNET_M), -fit[0]
    # The inverse time to contact is smooth where the closing speed crosses zero.
    urgency = closing / max(near - BONNET_M, MIN_GAP_M)
    # A far object's speed is read from a pixel or two: trust it less, as its error grows.
    urgency *= min(1.0, (TRUSTED_M / near) ** 2)
    contact = 1.0 / urgency if urgency > 1 / MAX_CONTACT_S else MAX_CONTACT_S
    miss = abs(lateral[1] + lateral[0] * contact) - (HALF_EGO_M + half_width)
    return urgency / (1 + math.exp(min(miss / MISS_SCALE_M, 50.0)))


class PhysicsScorer:
    """Windows -> ``(B,)`` risk read from their road users' boxes; lights and signs ignored."""

    def __init__(self, camera: Camera | None = None) -> None:
        self.camera = camera or Camera()

    def __call__(self, windows: Sequence[Sequence[Frame]]) -> np.ndarray:
        return np.array([self.window_risk(w) for w in windows])

    def window_risk(self, frames: Sequence[Frame]) -> float:
        """Risk of the most urgent road user, of those seen in at least three frames."""
        tracks: dict[int, list[tuple[float, np.ndarray]]] = {}
        categories: dict[int, str] = {}
        for k, frame in enumerate(frames):
            scale = np.array([frame.width, frame.height] * 2, dtype=np.float64)
            for d in frame.detections:
                if d.category in CLUTTER_CATEGORIES or d.track_id is None:
                    continue
                tracks.setdefault(d.track_id, []).append((k * DT, np.asarray(d.bbox) / scale))
                categories[d.track_id] = d.category
        score = -math.inf
        for track_id, seen in tracks.items():
            if len(seen) < 3:
                continue
            times = np.array([s[0] for s in seen])
            boxes = np.stack([s[1] for s in seen])
            # A box cut by the image's edge no longer shows where its object stands, so frames
            # weigh less the nearer their box comes to it.
            margin = np.minimum(np.minimum(boxes[:, 0], 1 - boxes[:, 2]), 1 - boxes[:, 3])
            weight = np.clip((margin - EDGE) / EDGE_RAMP, 0.0, 1.0)
            if (weight > 0).sum() < 3:
                ahead = boxes[-1, 0] < 0.5 < boxes[-1, 2] and margin[-1] <= EDGE
                score = max(score, NEAR_URGENCY) if ahead else score
                continue
            used = weight > 0
            half = HALF_WIDTH_M.get(categories[track_id], 0.4)
            score = max(
                score,
                object_score(times[used], boxes[used], weight[used], half, self.camera),
            )
        return 1 / (1 + math.exp(-SLOPE * (max(score, FLOOR) - OFFSET)))
