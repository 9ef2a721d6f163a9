"""A small scenario builder of the suite's own: road scenes to detector frames.

The ego drives in the centre of a straight road with 3.5 m lanes; every other agent is a
lateral offset and a longitudinal gap over time (bumper to bumper, metres), sampled at 10 Hz
over a window of ``T`` frames. A pinhole camera on the ego (:mod:`curve_lab.behaviour.camera`)
projects them, so near objects are large and low in the image; the detector
(:mod:`curve_lab.behaviour.detector`) adds box jitter, misses detections at random, and reports
whole-pixel boxes at the scene's resolution.

Families (``risky``: the ego's footprint is touched within the window or the next second if
nobody reacts; ``benign``: it is not):

- risky: ``closing_lead``, ``braking_lead``, ``cut_in_left``, ``cut_in_right``,
  ``crossing_pedestrian``;
- benign: ``steady_traffic``, ``passing_vehicle``, ``parked_cars``, ``stopped_traffic``.

Every builder is ``builder(rng, window, **overrides) -> Scene``; it draws all its parameters
from ``rng`` in a fixed order and then applies ``overrides``, so two scenes built from equally
seeded generators differ only in the overridden parameters. Light/sign objects are never part
of a family; :mod:`curve_lab.behaviour.edits` adds, removes, moves or flickers them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from curve_lab.behaviour.camera import Camera
from curve_lab.behaviour.detector import (
    DEFAULT_NOISE,
    DT,
    RESOLUTIONS,
    DetectorNoise,
    Scene,
    Track,
    observe,
)

HORIZON_S = 1.0  # a risky scene's contact happens at most this long after its last frame
LANE_M = 3.5
BONNET_M = 1.75  # the camera sits this far behind the ego's front bumper
CAR = (4.5, 1.8, 1.5)  # length, width, height (m)
PED = (0.5, 0.6, 1.75)
DEFAULT_CAMERA = Camera()  # the source domain's: 90 deg field of view, 1.6 m up, 2 deg down


@dataclass(frozen=True)
class Agent:
    """A road user: ``lateral (T,)`` centre offset and ``gap (T,)`` from the ego's front bumper
    to its near face, in metres; ``dims`` is length, width, height."""

    category: str
    lateral: np.ndarray
    gap: np.ndarray
    dims: tuple[float, float, float] = CAR


def observe_agents(
    agents: list[Agent], rng: np.random.Generator, noise: DetectorNoise, camera: Camera
) -> tuple[Track, ...]:
    """What the detector reports of ``agents`` (track ids ``1..K`` in their order)."""
    lateral = np.stack([a.lateral for a in agents], axis=1)  # (T, K)
    distance = np.stack([a.gap for a in agents], axis=1) + BONNET_M
    dims = np.array([a.dims for a in agents], dtype=np.float64)
    categories = [a.category for a in agents]
    return observe(categories, lateral, distance, dims, rng, noise, camera)


class Params:
    """Drawn scene parameters, each replaced by its override if one is given."""

    def __init__(self, overrides: Mapping[str, float]) -> None:
        self.overrides = dict(overrides)
        self.used: set[str] = set()

    def __call__(self, name: str, drawn: float) -> float:
        """``overrides[name]`` if given, else ``drawn`` (which the caller has drawn either way)."""
        self.used.add(name)
        return float(self.overrides.get(name, drawn))

    def check(self) -> None:
        """Raise ``ValueError`` for an override that names no parameter of the scene."""
        unknown = sorted(set(self.overrides) - self.used)
        if unknown:
            raise ValueError(f"unknown scene parameters {unknown}; known: {sorted(self.used)}")


def _times(window: int) -> tuple[np.ndarray, float]:
    """Frame times ``(T,)`` in seconds and the last frame's time."""
    t = np.arange(window) * DT
    return t, float(t[-1])


def _bystanders(
    rng: np.random.Generator,
    window: int,
    lanes: tuple[int, ...] = (-1, 1),
    closing: tuple[float, float] = (-2.0, 2.0),
    gap: tuple[float, float] = (20.0, 70.0),
) -> list[Agent]:
    """0-2 cars in the lanes ``lanes`` (-1 left, +1 right) at a steady-ish gap."""
    t, _ = _times(window)
    out = []
    for _ in range(int(rng.integers(0, 3))):
        lane = lanes[int(rng.integers(len(lanes)))]
        lateral = lane * LANE_M + rng.normal(0.0, 0.15)
        start, speed = rng.uniform(*gap), rng.uniform(*closing)
        out.append(Agent("car", np.full(window, lateral), start - speed * t))
    return out


def _scene(
    family: str,
    risky: bool,
    agents: list[Agent],
    rng: np.random.Generator,
    noise: DetectorNoise,
    camera: Camera,
) -> Scene:
    """Draw the resolution and the detector's noise, in that order, and observe ``agents``."""
    width, height = RESOLUTIONS[int(rng.integers(len(RESOLUTIONS)))]
    window = len(agents[0].gap)
    return Scene(family, risky, width, height, window, observe_agents(agents, rng, noise, camera))


# ------------------------------------------------------------------------------ risky families
def closing_lead(
    rng: np.random.Generator,
    window: int,
    noise: DetectorNoise = DEFAULT_NOISE,
    camera: Camera = DEFAULT_CAMERA,
    **overrides: float,
) -> Scene:
    """A lead in the ego lane closing at 5-10 m/s; contact 0.2-0.9 s after the last frame."""
    p = Params(overrides)
    speed = p("closing_speed", rng.uniform(5.0, 10.0))
    end_gap = p("end_gap", speed * rng.uniform(0.2, 0.9))
    lateral = p("lateral", rng.normal(0.0, 0.2))
    p.check()
    t, t_end = _times(window)
    lead = Agent("car", np.full(window, lateral), end_gap + speed * (t_end - t))
    return _scene("closing_lead", True, [lead, *_bystanders(rng, window)], rng, noise, camera)


def braking_lead(
    rng: np.random.Generator,
    window: int,
    noise: DetectorNoise = DEFAULT_NOISE,
    camera: Camera = DEFAULT_CAMERA,
    **overrides: float,
) -> Scene:
    """A lead at the ego's speed brakes at 6-9 m/s^2 from 0-0.4 s into the window; the ego
    does not react in time, so the gap closes within a second of the last frame."""
    p = Params(overrides)
    decel = p("decel", rng.uniform(6.0, 9.0))
    onset = p("onset", rng.uniform(0.0, 0.4))
    _, t_end = _times(window)
    reach = 0.5 * decel * (t_end + HORIZON_S - onset) ** 2  # gap closed by the horizon
    start_gap = p("start_gap", rng.uniform(0.3, 0.8) * reach)
    lateral = p("lateral", rng.normal(0.0, 0.2))
    p.check()
    t, _ = _times(window)
    gap = start_gap - 0.5 * decel * np.maximum(t - onset, 0.0) ** 2
    lead = Agent("car", np.full(window, lateral), gap)
    return _scene("braking_lead", True, [lead, *_bystanders(rng, window)], rng, noise, camera)


def _cut_in(
    side: int,
    rng: np.random.Generator,
    window: int,
    noise: DetectorNoise,
    camera: Camera,
    overrides: Mapping[str, float],
) -> Scene:
    """A slower car in the adjacent lane on ``side`` (-1 left, +1 right) drifts into the ego
    lane at 0.8-1.5 m/s and is touched 0.2-0.8 s after the last frame."""
    p = Params(overrides)
    lateral_speed = p("lateral_speed", rng.uniform(0.8, 1.5))
    contact_time = p("contact_time", rng.uniform(0.2, 0.8))
    contact_lateral = p("contact_lateral", rng.uniform(0.6, 1.6))  # overlaps the ego (< 1.8)
    closing = p("closing_speed", rng.uniform(2.0, 5.0))
    end_gap = p("end_gap", closing * contact_time)
    p.check()
    t, t_end = _times(window)
    offset = contact_lateral + lateral_speed * (t_end + contact_time - t)
    lateral = side * np.minimum(offset, LANE_M)  # lane keeping until the drift starts
    car = Agent("car", lateral, end_gap + closing * (t_end - t))
    family = "cut_in_left" if side < 0 else "cut_in_right"
    return _scene(family, True, [car, *_bystanders(rng, window, (-side,))], rng, noise, camera)


def cut_in_left(
    rng: np.random.Generator,
    window: int,
    noise: DetectorNoise = DEFAULT_NOISE,
    camera: Camera = DEFAULT_CAMERA,
    **overrides: float,
) -> Scene:
    """A cut-in from the left lane (see :func:`_cut_in`)."""
    return _cut_in(-1, rng, window, noise, camera, overrides)


def cut_in_right(
    rng: np.random.Generator,
    window: int,
    noise: DetectorNoise = DEFAULT_NOISE,
    camera: Camera = DEFAULT_CAMERA,
    **overrides: float,
) -> Scene:
    """A cut-in from the right lane (see :func:`_cut_in`)."""
    return _cut_in(1, rng, window, noise, camera, overrides)


def crossing_pedestrian(
    rng: np.random.Generator,
    window: int,
    noise: DetectorNoise = DEFAULT_NOISE,
    camera: Camera = DEFAULT_CAMERA,
    **overrides: float,
) -> Scene:
    """A pedestrian walks across the road at 1.2-2.2 m/s in front of an ego at 8-14 m/s and
    reaches its path 0.2-0.8 s after the last frame."""
    p = Params(overrides)
    ego_speed = p("ego_speed", rng.uniform(8.0, 14.0))
    contact_time = p("contact_time", rng.uniform(0.2, 0.8))
    walk = p("walk_speed", rng.uniform(1.2, 2.2))
    side = p("side", 1.0 if rng.random() < 0.5 else -1.0)  # +1 walks left to right
    contact_lateral = p("contact_lateral", rng.uniform(-0.8, 0.8))
    p.check()
    t, t_end = _times(window)
    lateral = contact_lateral + side * walk * (t - t_end - contact_time)
    gap = ego_speed * (t_end + contact_time - t)
    ped = Agent("ped", lateral, gap, PED)
    return _scene("crossing_pedestrian", True, [ped, *_bystanders(rng, window)], rng, noise, camera)


# ----------------------------------------------------------------------------- benign families
def steady_traffic(
    rng: np.random.Generator,
    window: int,
    noise: DetectorNoise = DEFAULT_NOISE,
    camera: Camera = DEFAULT_CAMERA,
    **overrides: float,
) -> Scene:
    """A lead in the ego lane at a constant 15-45 m gap (and, half the time, one farther ahead),
    with traffic in the adjacent lanes."""
    p = Params(overrides)
    gap = p("gap", rng.uniform(15.0, 45.0))
    drift = p("closing_speed", rng.normal(0.0, 0.2))
    lateral = p("lateral", rng.normal(0.0, 0.2))
    second = rng.random() < 0.5
    spacing = rng.uniform(20.0, 35.0)
    p.check()
    t, _ = _times(window)
    agents = [Agent("car", np.full(window, lateral), gap - drift * t)]
    if second:
        agents.append(Agent("car", np.full(window, -lateral), gap + spacing - drift * t))
    agents += _bystanders(rng, window, closing=(-1.0, 1.0))
    return _scene("steady_traffic", False, agents, rng, noise, camera)


def passing_vehicle(
    rng: np.random.Generator,
    window: int,
    noise: DetectorNoise = DEFAULT_NOISE,
    camera: Camera = DEFAULT_CAMERA,
    **overrides: float,
) -> Scene:
    """A car in an adjacent lane either overtakes the ego and pulls away or is overtaken by it
    (closing at 3-8 m/s, ending 0-8 m ahead); it keeps its lane."""
    p = Params(overrides)
    side = p("side", 1.0 if rng.random() < 0.5 else -1.0)
    speed = p("relative_speed", rng.uniform(3.0, 8.0))
    overtaken = p("overtaken", float(rng.random() < 0.5))  # 1: the ego overtakes it
    near_gap = p("near_gap", rng.uniform(0.0, 8.0))
    wobble = rng.normal(0.0, 0.15)
    lead = rng.random() < 0.5
    lead_gap = rng.uniform(25.0, 60.0)
    p.check()
    t, t_end = _times(window)
    gap = near_gap + speed * (t_end - t) if overtaken else near_gap + speed * t
    agents = [Agent("car", np.full(window, side * LANE_M + wobble), gap)]
    if lead:
        agents.append(Agent("car", np.full(window, -wobble), np.full(window, lead_gap)))
    agents += _bystanders(rng, window, (int(-side),))
    return _scene("passing_vehicle", False, agents, rng, noise, camera)


def parked_cars(
    rng: np.random.Generator,
    window: int,
    noise: DetectorNoise = DEFAULT_NOISE,
    camera: Camera = DEFAULT_CAMERA,
    **overrides: float,
) -> Scene:
    """2-4 cars parked at the right kerb (3.0-3.6 m from the ego's centre line), passed at
    6-12 m/s."""
    p = Params(overrides)
    ego_speed = p("ego_speed", rng.uniform(6.0, 12.0))
    first = p("first_gap", rng.uniform(3.0, 20.0))
    count = int(rng.integers(2, 5))
    spacing = rng.uniform(6.5, 10.0, size=count)
    kerb = rng.uniform(3.0, 3.6, size=count)
    p.check()
    t, _ = _times(window)
    starts = first + np.concatenate([[0.0], np.cumsum(spacing[:-1])])
    agents = [
        Agent("car", np.full(window, kerb[k]), starts[k] - ego_speed * t) for k in range(count)
    ]
    agents += _bystanders(rng, window, (-1,))
    return _scene("parked_cars", False, agents, rng, noise, camera)


def stopped_traffic(
    rng: np.random.Generator,
    window: int,
    noise: DetectorNoise = DEFAULT_NOISE,
    camera: Camera = DEFAULT_CAMERA,
    **overrides: float,
) -> Scene:
    """A queue of 2-4 stopped cars 10-40 m ahead in the ego lane (half the time one in the next
    lane too); the ego has almost stopped (0-0.5 m/s), so nothing closes."""
    p = Params(overrides)
    ego_speed = p("ego_speed", rng.uniform(0.0, 0.5))
    first = p("gap", rng.uniform(10.0, 40.0))
    count = int(rng.integers(2, 5))
    spacing = rng.uniform(6.5, 9.0, size=count)
    wobble = rng.normal(0.0, 0.2, size=count)
    neighbour = rng.random() < 0.5
    neighbour_lane = 1.0 if rng.random() < 0.5 else -1.0
    neighbour_gap = rng.uniform(8.0, 30.0)
    p.check()
    t, _ = _times(window)
    starts = first + np.concatenate([[0.0], np.cumsum(spacing[:-1])])
    agents = [
        Agent("car", np.full(window, wobble[k]), starts[k] - ego_speed * t) for k in range(count)
    ]
    if neighbour:
        lateral = np.full(window, neighbour_lane * LANE_M)
        agents.append(Agent("car", lateral, neighbour_gap - ego_speed * t))
    return _scene("stopped_traffic", False, agents, rng, noise, camera)


Builder = Callable[..., Scene]
RISKY: dict[str, Builder] = {
    "closing_lead": closing_lead,
    "braking_lead": braking_lead,
    "cut_in_left": cut_in_left,
    "cut_in_right": cut_in_right,
    "crossing_pedestrian": crossing_pedestrian,
}
BENIGN: dict[str, Builder] = {
    "steady_traffic": steady_traffic,
    "passing_vehicle": passing_vehicle,
    "parked_cars": parked_cars,
    "stopped_traffic": stopped_traffic,
}
FAMILIES: dict[str, Builder] = {**RISKY, **BENIGN}
