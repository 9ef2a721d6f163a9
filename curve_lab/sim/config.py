"""The generator's one configuration dataclass and the three named domains.

Every knob of the benchmark, the seed included, is a field of :class:`SimConfig`; a domain is a
preset of it (``source``, ``shifted``, ``real_like``). The presets are fixed by
``docs/benchmark.md`` and must not be tuned toward any method: change a preset only to fix a bug
in the simulation, and record why there.
"""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass, field
from typing import Any

# Bump whenever a change alters generated data for an unchanged config (physics, observation,
# seeding), so results record which benchmark they were measured on.
GENERATOR_VERSION = "1.0"

# Names the mixes may use; scenarios.py implements each of them.
LAYOUTS: tuple[str, ...] = ("highway", "urban", "junction", "unstructured")
CONFLICTS: tuple[str, ...] = (
    "cut_in",  # a car in an adjacent lane changes into the ego lane with a too-small gap
    "lead_brake",  # the leader in the ego lane brakes hard
    "ego_lane_change",  # the ego changes lanes into a car in its blind spot
    "ped_cross",  # a pedestrian or cyclist crosses in front of the ego
    "junction_cross",  # a car on the cross road runs its red light
    "oncoming_drift",  # an oncoming car drifts (overtakes) into the ego lane
)

Range = tuple[float, float]


@dataclass(frozen=True)
class SimConfig:
    """All knobs of one benchmark domain; defaults are the ``source`` domain (CARLA-SR-like).

    ``(lo, hi)`` ranges are sampled uniformly once per episode. Mixes are relative weights
    (normalised internally). Times are seconds, distances metres, speeds m/s, angles degrees.
    """

    # --- identity and sizes ------------------------------------------------------------------
    name: str = "source"
    seed: int = 0
    num_sequences: int = 1043  # generate_sequences: one 10-frame window per episode
    window: int = 10  # T, frames per sequence
    horizon_steps: int = 10  # label looks this many steps past the window's last frame (1 s)
    episode_steps: int = 50  # kept steps of generate_episodes (5 s at 10 Hz)
    warmup_steps: int = 20  # simulated before the first kept step, never observed
    dt: float = 0.1  # seconds per step (10 Hz)
    chunk_size: int = 64  # episodes simulated together (vectorisation only; fixed for determinism)

    # --- image and camera (observation) --------------------------------------------------------
    image_width: int = 128
    image_height: int = 72
    camera_height_m: Range = (1.6, 1.6)  # mount height above the road
    camera_pitch_deg: Range = (2.0, 2.0)  # positive looks down
    camera_roll_deg: Range = (0.0, 0.0)
    camera_hfov_deg: Range = (90.0, 90.0)  # horizontal field of view (CARLA's default is 90)
    camera_forward_m: Range = (0.5, 0.5)  # mount position ahead of the ego's centre
    max_range_m: float = 120.0  # the detector reports nothing farther (clear weather)
    min_box_px: float = 1.0  # boxes narrower or lower than this, after quantisation, are culled
    occlusion_drop: float = 0.75  # a box more than this fraction hidden by nearer agents is dropped
    max_detections: int = 40  # per frame, highest scores kept

    # --- world ---------------------------------------------------------------------------------
    layout_mix: dict[str, float] = field(default_factory=lambda: {"highway": 1.0})
    highway_lanes: tuple[int, int] = (3, 4)  # same-direction lanes, inclusive range
    urban_lanes: tuple[int, int] = (1, 2)  # lanes per direction on urban roads and junctions
    max_curvature: float = 1.0 / 800.0  # |1/m| of the gently curved roads (junctions are straight)
    highway_speed: Range = (20.0, 30.0)  # ego desired speed on highways
    urban_speed: Range = (8.0, 14.0)  # ego desired speed elsewhere
    traffic_gap_s: Range = (1.2, 3.5)  # time gap between consecutive background vehicles
    truck_share: float = 0.08  # background vehicles that are trucks/buses (category "car")
    two_wheeler_share: float = 0.05  # background vehicles that are motorbikes or bicycles
    sidewalk_peds_per_100m: float = 0.0  # pedestrians walking on each sidewalk
    parked_per_100m: float = 0.0  # parked cars along the right kerb (urban, unstructured)
    roadside_spacing_m: Range = (25.0, 55.0)  # signs (and lights) along each road side
    roadside_light_share: float = 0.2  # roadside objects that are traffic lights, not signs
    max_agents: int = 64  # ego included; the farthest background agents are dropped beyond it

    # --- scenario mix (controls the positive ratio; never relabel) ------------------------------
    conflict_share: float = 0.294  # episodes with a conflict manoeuvre
    conflict_mix: dict[str, float] = field(
        default_factory=lambda: {"cut_in": 0.45, "lead_brake": 0.25, "ego_lane_change": 0.3}
    )
    unresolved_share: float = 0.5  # conflicts that nobody resolves (distracted ego, no yield)
    yield_share: float = 0.5  # resolved conflicts where the other party yields (ego brakes too)
    safe_lane_change_share: float = 0.6  # non-conflict episodes with gap-accepted lane changes
    conflict_time_frac: Range = (0.25, 0.85)  # nominal conflict time, fraction of kept steps

    # --- environment (observation only) --------------------------------------------------------
    weather_mix: dict[str, float] = field(default_factory=lambda: {"clear_noon": 1.0})
    # Spurious cue: probability that an episode shows persistent light/sign clutter, by label.
    cue_p_risky: float = 0.8  # P(clutter | episode has ego contact)
    cue_p_safe: float = 0.2  # P(clutter | no ego contact)
    cue_objects: Range = (2.0, 5.0)  # clutter objects per cued episode (rounded)
    cue_presence: float = 0.85  # per-frame probability that each clutter object is detected

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ``ValueError`` on an inconsistent configuration."""
        for name in ("num_sequences", "window", "episode_steps", "chunk_size", "max_detections"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("seed", "horizon_steps", "warmup_steps"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.image_width < 8 or self.image_height < 8:
            raise ValueError(f"image too small: {self.image_width}x{self.image_height}")
        if self.max_agents < 2:
            raise ValueError(f"max_agents must be >= 2, got {self.max_agents}")
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, tuple) and len(value) == 2 and value[0] > value[1]:
                raise ValueError(f"{f.name} must be a (lo, hi) range with lo <= hi, got {value}")
        for name in (
            "conflict_share",
            "unresolved_share",
            "yield_share",
            "safe_lane_change_share",
            "cue_p_risky",
            "cue_p_safe",
            "cue_presence",
            "truck_share",
            "two_wheeler_share",
            "roadside_light_share",
            "occlusion_drop",
        ):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if not 0.0 <= self.conflict_time_frac[0] <= self.conflict_time_frac[1] <= 1.0:
            raise ValueError(
                f"conflict_time_frac must lie in [0, 1], got {self.conflict_time_frac}"
            )
        self._check_mix("layout_mix", LAYOUTS)
        self._check_mix("conflict_mix", CONFLICTS)
        from curve_lab.sim.observe import WEATHERS  # local: observe imports nothing from here

        self._check_mix("weather_mix", tuple(WEATHERS))

    def _check_mix(self, name: str, known: tuple[str, ...]) -> None:
        mix = getattr(self, name)
        unknown = sorted(set(mix) - set(known))
        if unknown:
            raise ValueError(f"{name} has unknown keys {unknown}; known: {list(known)}")
        if any(w < 0 for w in mix.values()) or sum(mix.values()) <= 0:
            raise ValueError(f"{name} weights must be >= 0 with a positive sum, got {mix}")

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready copy (tuples become lists)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SimConfig:
        known = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise ValueError(f"unknown SimConfig fields: {unknown}")
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return cls(**values)


# DeepAccident's 14 weather/lighting conditions (paper App. E), the shifted domain's mix.
_DEEPACCIDENT_WEATHERS = (
    "clear_noon",
    "clear_night",
    "clear_sunset",
    "cloudy_noon",
    "cloudy_sunset",
    "soft_rain_noon",
    "soft_rain_sunset",
    "mid_rain_noon",
    "mid_rain_sunset",
    "hard_rain_noon",
    "hard_rain_sunset",
    "hard_rain_night",
    "wet_cloudy_noon",
    "wet_cloudy_sunset",
)

PRESETS: dict[str, SimConfig] = {
    # CARLA-SR-like source: low resolution, clear weather, highway lane changes, ~14% positive,
    # light/sign clutter spuriously tied to the label (0.8 vs 0.2).
    "source": SimConfig(),
    # DeepAccident-like zero-shot target: 1600x900, 14 weathers, junctions and urban maps, denser
    # traffic, accident-prone (~45% positive); clutter independent of the label.
    "shifted": SimConfig(
        name="shifted",
        num_sequences=1000,
        image_width=1600,
        image_height=900,
        camera_height_m=(1.7, 2.0),
        camera_pitch_deg=(0.0, 4.0),
        camera_hfov_deg=(65.0, 75.0),
        camera_forward_m=(0.3, 0.8),
        layout_mix={"junction": 0.4, "urban": 0.35, "highway": 0.25},
        traffic_gap_s=(1.0, 2.6),
        truck_share=0.1,
        two_wheeler_share=0.12,
        sidewalk_peds_per_100m=3.0,
        parked_per_100m=3.0,
        roadside_spacing_m=(18.0, 40.0),
        roadside_light_share=0.3,
        conflict_share=0.763,
        conflict_mix={
            "cut_in": 0.2,
            "lead_brake": 0.15,
            "ego_lane_change": 0.1,
            "ped_cross": 0.2,
            "junction_cross": 0.25,
            "oncoming_drift": 0.1,
        },
        unresolved_share=0.6,
        weather_mix={w: 1.0 for w in _DEEPACCIDENT_WEATHERS},
        cue_p_risky=0.5,
        cue_p_safe=0.5,
    ),
    # DoTA-like real-world target: 128x72 dash-cams with varied mount, unstructured roads with
    # mixed road users, varied weather (~46% positive); clutter independent of the label.
    "real_like": SimConfig(
        name="real_like",
        num_sequences=1000,
        camera_height_m=(1.1, 1.9),
        camera_pitch_deg=(-3.0, 8.0),
        camera_roll_deg=(-4.0, 4.0),
        camera_hfov_deg=(55.0, 110.0),
        camera_forward_m=(0.0, 1.2),
        layout_mix={"unstructured": 0.6, "urban": 0.25, "highway": 0.15},
        max_curvature=1.0 / 250.0,
        urban_speed=(8.0, 18.0),
        traffic_gap_s=(1.2, 3.5),
        truck_share=0.12,
        two_wheeler_share=0.3,
        sidewalk_peds_per_100m=2.0,
        parked_per_100m=2.0,
        roadside_spacing_m=(30.0, 80.0),
        roadside_light_share=0.15,
        conflict_share=0.746,
        conflict_mix={
            "cut_in": 0.25,
            "lead_brake": 0.25,
            "ped_cross": 0.25,
            "oncoming_drift": 0.15,
            "junction_cross": 0.1,
        },
        unresolved_share=0.62,
        weather_mix={
            "clear_noon": 3.0,
            "cloudy_noon": 1.0,
            "clear_sunset": 1.0,
            "clear_night": 1.5,
            "soft_rain_noon": 1.0,
            "hard_rain_night": 0.5,
            "fog_noon": 0.5,
            "snow_noon": 0.5,
        },
        cue_p_risky=0.5,
        cue_p_safe=0.5,
    ),
}


def get_preset(name: str, **overrides: Any) -> SimConfig:
    """The named domain's config, with any field overridden by keyword.

    Args:
        name (str): ``"source"``, ``"shifted"`` or ``"real_like"``.
        **overrides: SimConfig fields, e.g. ``seed=1, num_sequences=200``.

    Raises:
        KeyError: unknown preset. ``ValueError``: unknown field or inconsistent values.
    """
    if name not in PRESETS:
        raise KeyError(f"unknown preset {name!r}; expected one of {sorted(PRESETS)}")
    known = {f.name for f in dataclasses.fields(SimConfig)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"unknown SimConfig fields: {unknown}")
    return dataclasses.replace(PRESETS[name], **overrides)
