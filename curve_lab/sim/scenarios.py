"""Episode set-up: the road, the scenario's actors, background traffic, pedestrians, furniture.

A scenario is either ``"none"`` (ordinary driving, possibly with gap-accepted lane changes close
to the ego) or one conflict manoeuvre of :data:`curve_lab.sim.config.CONFLICTS`, placed so that
without any reaction the conflict point is reached at a nominal time ``t_c`` inside the kept
steps. The outcome decides who reacts, never the label: ``"unresolved"`` (the ego is distracted,
the other party does not yield), ``"ego_reacts"`` (an attentive ego brakes or aborts),
``"other_yields"`` (the other party aborts or stops; the ego is attentive too). Whether the ego's
footprint is then touched is up to the kinematics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from curve_lab.sim.agents import (
    BICYCLE,
    CAR,
    CROSSER,
    IDM,
    KIND_DIMS,
    MOTO,
    PED,
    STATIC,
    TRUCK,
    WALKER,
    AgentBuilder,
    AgentTable,
)
from curve_lab.sim.config import SimConfig
from curve_lab.sim.world import Road, StaticObjects, roadside_objects

# Which conflicts each layout can stage, and how a resolved conflict of each kind is resolved.
_FEASIBLE: dict[str, tuple[str, ...]] = {
    "highway": ("cut_in", "lead_brake", "ego_lane_change"),
    "urban": ("cut_in", "lead_brake", "ego_lane_change", "ped_cross", "oncoming_drift"),
    "junction": ("junction_cross", "ped_cross", "lead_brake", "cut_in", "oncoming_drift"),
    "unstructured": ("cut_in", "lead_brake", "ped_cross", "oncoming_drift", "junction_cross"),
}
_RESOLUTIONS: dict[str, tuple[str, ...]] = {
    "cut_in": ("ego_reacts", "other_yields"),
    "lead_brake": ("ego_reacts",),
    "ego_lane_change": ("ego_reacts",),
    "ped_cross": ("ego_reacts", "other_yields"),
    "junction_cross": ("ego_reacts", "other_yields"),
    "oncoming_drift": ("other_yields",),
}
EGO_ZONE_M = (12.0, 20.0)  # background vehicles kept this far behind / ahead of the ego (own lane)
DISTRACTED = {"tau": 2.6, "anticipation": 0.0}  # reacts only after the episode's conflict


def _clear_ahead(speed: float) -> float:
    """Free road a scripted actor needs ahead so that IDM leaves its speed alone (metres)."""
    return 25.0 + 2.5 * speed


@dataclass
class EpisodeSetup:
    """Everything the physics needs for one episode (the observation is drawn later)."""

    road: Road
    agents: AgentTable
    statics: StaticObjects
    scenario: str
    outcome: str  # "none", "unresolved", "ego_reacts", "other_yields"
    conflict_time: float  # nominal conflict time in seconds after the first kept step (nan: none)
    ego_speed: float
    meta: dict = field(default_factory=dict)


def choose(rng: np.random.Generator, mix: dict[str, float]) -> str:
    """One key of ``mix``, drawn with probability proportional to its weight."""
    names = list(mix)
    w = np.array([mix[n] for n in names], dtype=np.float64)
    return names[int(rng.choice(len(names), p=w / w.sum()))]


def _overlap_progress(lateral_move: float, half_sum: float) -> float:
    """Progress ``p`` of a smoothstep lane change at which the footprints first overlap laterally.

    Solves ``S(p) = 1 - half_sum / lateral_move`` with ``S(p) = 3p^2 - 2p^3`` by bisection.
    """
    target = min(max(1.0 - half_sum / max(lateral_move, 1e-6), 0.0), 1.0)
    lo, hi = 0.0, 1.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if mid * mid * (3 - 2 * mid) < target else (lo, mid)
    return 0.5 * (lo + hi)


class _Episode:
    """Builder state of one episode; the scenario methods add their actors and exclusion zones."""

    def __init__(self, cfg: SimConfig, rng: np.random.Generator, kept_steps: int) -> None:
        self.cfg, self.rng = cfg, rng
        self.t0 = -cfg.warmup_steps * cfg.dt  # simulation start, seconds
        self.duration = kept_steps * cfg.dt
        self.builder = AgentBuilder()
        self.zones: list[tuple[float, float, float]] = []  # (lane d, s_lo, s_hi) kept clear
        self.protected: list[int] = [0]
        self.cross_traffic_done = False

    # --- ego -----------------------------------------------------------------------------------
    def add_ego(self, road: Road, lane_d: float, speed: float) -> None:
        self.road, self.ego_d, self.v_e = road, lane_d, speed
        self.s_e0 = speed * self.t0  # the ego passes s = 0 at the first kept step
        self.builder.add(CAR, IDM, self.s_e0, lane_d, speed, a_max=2.0, b_max=9.0)
        lo, hi = EGO_ZONE_M
        self.zones.append((lane_d, self.s_e0 - lo, self.s_e0 + hi))

    def set_attention(self, attentive: bool) -> None:
        rng = self.rng
        if attentive:
            params = {"tau": rng.uniform(0.3, 0.8), "anticipation": rng.uniform(1.5, 2.5)}
        else:  # a distracted ego reacts far too late to anything that happens in the episode
            params = {"tau": rng.uniform(2.2, 3.0), "anticipation": 0.0}
        self.builder.rows[0].update(params)

    def draw_scenario(self, mix_u: float) -> tuple[str, str]:
        """``(scenario, outcome)`` from the mixes, among the conflicts this road can stage.

        ``mix_u`` in ``[0, 1)`` picks the class: conflict below ``conflict_share``, unresolved
        below ``conflict_share * unresolved_share``.
        """
        cfg, rng, road = self.cfg, self.rng, self.road
        if mix_u >= cfg.conflict_share:
            return "none", "none"
        feasible = {
            k: w
            for k, w in cfg.conflict_mix.items()
            if w > 0
            and k in _FEASIBLE[road.layout]
            and (k not in ("cut_in", "ego_lane_change") or self._adjacent_lanes())
            and (k != "oncoming_drift" or road.lanes_opp > 0)
        }
        if not feasible:
            return "none", "none"
        scenario = choose(rng, feasible)
        if mix_u < cfg.conflict_share * cfg.unresolved_share:
            return scenario, "unresolved"
        options = _RESOLUTIONS[scenario]
        if len(options) == 1:
            return scenario, options[0]
        return scenario, "other_yields" if rng.random() < cfg.yield_share else "ego_reacts"

    def ego_s(self, t: float) -> float:
        """Ego centre at time ``t`` if it cruised."""
        return self.s_e0 + self.v_e * (t - self.t0)

    def scenario_agent(self, *args: float, **params: float) -> int:
        row = self.builder.add(*args, **params)
        self.protected.append(row)
        return row

    # --- conflicts -----------------------------------------------------------------------------
    def lead_brake(self, t_c: float, outcome: str) -> None:
        rng, v = self.rng, self.v_e
        kind = MOTO if self.road.layout == "unstructured" and rng.random() < 0.3 else CAR
        headway = rng.uniform(0.8, 1.6)
        gap = max(v * headway, 6.0)
        decel = rng.uniform(6.0, 9.0) if outcome == "unresolved" else rng.uniform(4.0, 8.0)
        stop_dist = v * v / (2 * decel)
        # Time from the lead's braking to contact if the ego kept its speed.
        delay = math.sqrt(2 * gap / decel) if gap <= stop_dist else (gap + stop_dist) / v
        t_brake = max(t_c - delay, self.t0 + 0.5)
        half = 0.5 * (KIND_DIMS[CAR, 0] + KIND_DIMS[kind, 0])
        s_lead = self.s_e0 + half + gap
        self.builder.rows[0]["headway"] = 0.9 * headway  # the ego is settled at this headway
        self.scenario_agent(kind, IDM, s_lead, self.ego_d, v, brake_time=t_brake, brake_decel=decel)
        self.zones.append((self.ego_d, self.s_e0 - 12.0, s_lead + _clear_ahead(v)))

    def cut_in(self, t_c: float, outcome: str) -> None:
        rng, road = self.rng, self.road
        lanes = self._adjacent_lanes()
        d_c = lanes[int(rng.integers(len(lanes)))]
        kind = MOTO if road.layout != "highway" and rng.random() < 0.3 else CAR
        dv = rng.uniform(2.0, 7.0)
        v_c = max(self.v_e - dv, 3.0)
        dv = self.v_e - v_c
        duration = rng.uniform(1.2, 2.2)
        half_d = 0.5 * (KIND_DIMS[CAR, 1] + KIND_DIMS[kind, 1])
        p_star = _overlap_progress(abs(d_c - self.ego_d), half_d)
        gap_c = rng.uniform(-1.0, 1.0 * dv)  # bumper gap when the footprints start to overlap
        half_s = 0.5 * (KIND_DIMS[CAR, 0] + KIND_DIMS[kind, 0])
        s_c0 = self.s_e0 + dv * (t_c - self.t0) + half_s + gap_c
        start = t_c - p_star * duration
        abort = start + rng.uniform(0.25, 0.45) * duration if outcome == "other_yields" else np.inf
        distracted = DISTRACTED if outcome == "unresolved" else {}
        self.scenario_agent(
            kind,
            IDM,
            s_c0,
            d_c,
            v_c,
            lc_start=start,
            lc_target=self.ego_d,
            lc_duration=duration,
            lc_gap_check=False,
            lc_abort=abort,
            **distracted,
        )
        # Oncoming traffic in an overtaking lane must not meet the overtaker head-on.
        overtaking = self.road.layout == "unstructured"
        reach = _clear_ahead(v_c) + (15.0 * (self.duration - self.t0) if overtaking else 0.0)
        self.zones.append((d_c, s_c0 - 15.0, s_c0 + reach))
        self.zones.append((self.ego_d, self.s_e0 - 12.0, self.ego_s(t_c) + 45.0))

    def ego_lane_change(self, t_c: float, outcome: str) -> None:
        rng = self.rng
        lanes = self._adjacent_lanes()
        d_t = lanes[int(rng.integers(len(lanes)))]
        duration = rng.uniform(2.0, 3.5)
        p_star = _overlap_progress(abs(d_t - self.ego_d), KIND_DIMS[CAR, 1])
        start = t_c - p_star * duration
        ego = self.builder.rows[0]
        ego.update(lc_start=start, lc_target=d_t, lc_duration=duration, lc_gap_check=False)
        if outcome != "unresolved":  # the ego checks its mirror and steers back
            ego["lc_abort"] = start + rng.uniform(0.25, 0.45) * duration
        v_o = self.v_e + rng.uniform(-1.5, 2.0)
        offset = rng.uniform(-4.5, 3.0)  # other's centre relative to the ego's at t_c
        s_o0 = self.s_e0 + offset - (v_o - self.v_e) * (t_c - self.t0)
        other = DISTRACTED if outcome == "unresolved" else {}
        self.scenario_agent(CAR, IDM, s_o0, d_t, v_o, **other)
        self.zones.append((d_t, s_o0 - 15.0, s_o0 + _clear_ahead(v_o)))
        self.zones.append((self.ego_d, self.s_e0 - 12.0, self.ego_s(t_c) + 40.0))

    def ped_cross(self, t_c: float, outcome: str) -> None:
        rng, road = self.rng, self.road
        kind = PED if rng.random() < 0.7 else BICYCLE
        speed = rng.uniform(1.2, 2.2) if kind == PED else rng.uniform(3.0, 5.0)
        from_right = rng.random() < 0.7
        sign = 1.0 if from_right else -1.0
        d_start = road.right_sidewalk if from_right else road.left_sidewalk
        # The crosser moves across the road, so its length lies along d and its width along s.
        half_d = 0.5 * KIND_DIMS[CAR, 1] + 0.5 * KIND_DIMS[kind, 0]
        half_s = 0.5 * KIND_DIMS[CAR, 0] + 0.5 * KIND_DIMS[kind, 1]
        # The ego's front reaches the crosser's line at t_c, the crosser enters the corridor
        # shortly before.
        s_p = self.ego_s(t_c) + half_s - rng.uniform(0.0, 1.0)
        t_enter = t_c - rng.uniform(0.0, 0.6) * (2 * half_d) / speed
        d_enter = self.ego_d - sign * half_d
        start = t_enter - abs(d_enter - d_start) / speed
        if start < self.t0:  # would have had to start before the simulation: start closer
            d_start = d_enter - sign * speed * (t_enter - self.t0)
            start = self.t0
        stop = np.nan
        if outcome == "other_yields":
            stop = d_enter - sign * rng.uniform(0.3, 1.0)
        psi = sign * math.pi / 2
        self.scenario_agent(
            kind,
            CROSSER,
            s_p,
            d_start,
            psi=psi,
            cross_time=start,
            cross_speed=sign * speed,
            cross_stop=stop,
        )
        if road.parking and from_right and rng.random() < 0.6:  # a parked car hides the crosser
            self.scenario_agent(CAR, STATIC, s_p - rng.uniform(3.5, 6.0), road.right_kerb / 2)
        self.zones.append((self.ego_d, self.s_e0 - 12.0, s_p + 30.0))

    def junction_cross(self, t_c: float, outcome: str) -> None:
        rng, road = self.rng, self.road
        sign = 1.0 if rng.random() < 0.5 else -1.0  # +1: comes from the right
        v_x = rng.uniform(7.0, 13.0)
        half_x = 0.5 * KIND_DIMS[CAR, 0]  # the crosser's half extent along d
        s_x = self.ego_s(t_c) + 0.5 * KIND_DIMS[CAR, 0] + 0.5 * KIND_DIMS[CAR, 1]
        s_x -= rng.uniform(0.0, 1.5)
        # Right-hand traffic: a car moving to +d uses the cross lane nearer the ego.
        junction_s = s_x + sign * 1.75
        d_tc = self.ego_d - sign * (0.5 * KIND_DIMS[CAR, 1] + half_x)
        d_x0 = d_tc - sign * v_x * (t_c - self.t0)
        stop = np.nan
        if outcome == "other_yields":
            edge = road.right_kerb - 1.0 if sign > 0 else road.left_edge + 1.0
            stop = edge - sign * half_x
        self.scenario_agent(
            CAR,
            CROSSER,
            s_x,
            d_x0,
            psi=sign * math.pi / 2,
            cross_time=-np.inf,
            cross_speed=sign * v_x,
            cross_stop=stop,
        )
        self.road = road = Road(
            layout=road.layout,
            curvature=0.0,
            lanes_fwd=road.lanes_fwd,
            lanes_opp=road.lanes_opp,
            lane_width=road.lane_width,
            parking=road.parking,
            junction_s=junction_s,
        )
        self._waiting_cross_traffic(exclude_lane=s_x)
        self.cross_traffic_done = True
        self.zones.append((self.ego_d, self.s_e0 - 12.0, junction_s + 40.0))

    def oncoming_drift(self, t_c: float, outcome: str) -> None:
        rng, road = self.rng, self.road
        d_o = road.opp_lane(0)
        v_o = rng.uniform(8.0, 15.0)
        duration = rng.uniform(1.5, 2.5)
        p_star = _overlap_progress(abs(d_o - self.ego_d), KIND_DIMS[CAR, 1])
        t_overlap = t_c - rng.uniform(0.1, 0.7)
        start = t_overlap - p_star * duration
        s_o0 = self.ego_s(t_c) + v_o * (t_c - self.t0) + KIND_DIMS[CAR, 0]
        abort = start + rng.uniform(0.2, 0.4) * duration if outcome == "other_yields" else np.inf
        distracted = DISTRACTED if outcome == "unresolved" else {}
        self.scenario_agent(
            CAR,
            IDM,
            s_o0,
            d_o,
            v_o,
            direction=-1,
            lc_start=start,
            lc_target=self.ego_d,
            lc_duration=duration,
            lc_gap_check=False,
            lc_abort=abort,
            **distracted,
        )
        self.zones.append((d_o, s_o0 - 30.0, s_o0 + 20.0))
        self.zones.append((self.ego_d, self.s_e0 - 12.0, self.ego_s(t_c) + 30.0))

    # --- ordinary driving ----------------------------------------------------------------------
    def safe_lane_change(self) -> None:
        """A gap-accepted lane change next to the ego: by the ego or by a car just ahead of it."""
        rng = self.rng
        lanes = self._adjacent_lanes()
        if not lanes:
            return
        d_t = lanes[int(rng.integers(len(lanes)))]
        when = rng.uniform(self.t0 + 0.5, self.duration - 0.5)
        duration = rng.uniform(3.0, 5.0)
        if rng.random() < 0.5:
            self.builder.rows[0].update(lc_start=when, lc_target=d_t, lc_duration=duration)
        else:
            v_c = self.v_e - rng.uniform(0.0, 3.0)
            s_c = self.ego_s(when) + rng.uniform(8.0, 30.0) - (self.v_e - v_c) * (when - self.t0)
            self.scenario_agent(
                CAR, IDM, s_c, d_t, v_c, lc_start=when, lc_target=self.ego_d, lc_duration=duration
            )
            self.zones.append((d_t, s_c - 15.0, s_c + _clear_ahead(v_c)))

    def lead_follow(self) -> None:
        """An ordinary leader in the ego lane at a comfortable headway."""
        rng = self.rng
        headway = rng.uniform(1.2, 2.5)
        s_lead = self.s_e0 + KIND_DIMS[CAR, 0] + self.v_e * headway
        self.scenario_agent(CAR, IDM, s_lead, self.ego_d, self.v_e * rng.uniform(0.97, 1.05))
        self.zones.append((self.ego_d, self.s_e0 - 12.0, s_lead + _clear_ahead(self.v_e)))

    def _adjacent_lanes(self) -> list[float]:
        """Same-direction lanes next to the ego's (the overtaking half on unstructured roads)."""
        road = self.road
        fwd = [road.fwd_lane(i) for i in range(road.lanes_fwd)]
        if road.layout == "unstructured":
            fwd.append(road.opp_lane(0))
        return [d for d in fwd if abs(abs(d - self.ego_d) - road.lane_width) < 1e-6]

    def _waiting_cross_traffic(self, exclude_lane: float = math.nan) -> None:
        """Cars queued at the cross road's stop lines (their light is red)."""
        rng, road = self.rng, self.road
        if math.isnan(road.junction_s):
            return
        for lane_s, side in ((road.junction_s - 1.75, -1.0), (road.junction_s + 1.75, 1.0)):
            if abs(lane_s - exclude_lane) < 1.0:
                continue
            edge = road.right_kerb - 2.0 if side < 0 else road.left_edge + 2.0
            for k in range(int(rng.integers(0, 3))):
                d = edge + side * (KIND_DIMS[CAR, 0] / 2 + k * (KIND_DIMS[CAR, 0] + 2.0))
                self.builder.add(CAR, STATIC, lane_s, d, psi=-side * math.pi / 2)

    # --- background ----------------------------------------------------------------------------
    def background(self) -> None:
        cfg, road = self.cfg, self.road
        total = self.duration - self.t0
        lanes = [(road.fwd_lane(i), 1) for i in range(road.lanes_fwd)]
        lanes += [(road.opp_lane(j), -1) for j in range(road.lanes_opp)]
        for d, direction in lanes:
            if direction > 0:
                s_lo, s_hi = self.s_e0 - 60.0, self.s_e0 + self.v_e * total + 130.0
            else:
                s_lo, s_hi = self.s_e0, self.s_e0 + 2.0 * self.v_e * total + 150.0
            self._lane_traffic(d, direction, s_lo, s_hi)
        if road.layout != "highway":
            self._pedestrians()
        if cfg.parked_per_100m > 0 and road.layout != "highway":
            self._parked()
        if road.layout == "junction" and not self.cross_traffic_done:
            self._waiting_cross_traffic()

    def _lane_traffic(self, d: float, direction: int, s_lo: float, s_hi: float) -> None:
        cfg, rng = self.cfg, self.rng
        unstructured = self.road.layout == "unstructured"
        lane_v = self.v_e * rng.uniform(0.85, 1.1) if direction > 0 else rng.uniform(8.0, 15.0)
        s = s_lo + rng.uniform(0.0, 30.0)
        while s < s_hi:
            r = rng.random()
            kind = TRUCK if r < cfg.truck_share else CAR
            if r > 1.0 - cfg.two_wheeler_share:
                kind = MOTO
            v = lane_v * rng.uniform(0.95, 1.05)
            if d == self.ego_d and direction > 0:  # never slower ahead / faster behind the ego
                v = self.v_e * (rng.uniform(1.0, 1.15) if s > self.s_e0 else rng.uniform(0.85, 1.0))
            length = KIND_DIMS[kind, 0]
            clear = all(
                abs(zd - d) > 1.0 or s + length / 2 < lo or s - length / 2 > hi
                for zd, lo, hi in self.zones
            )
            if clear:
                params: dict[str, float] = {"headway": rng.uniform(1.0, 1.8)}
                if unstructured:
                    params.update(
                        wander_amp=rng.uniform(0.1, 0.5),
                        wander_freq=rng.uniform(0.3, 1.0),
                        wander_phase=rng.uniform(0, 2 * math.pi),
                    )
                if direction > 0 and rng.random() < 0.15:  # an ordinary, gap-accepted change
                    target = self._neighbour_lane(d)
                    if target is not None:
                        params.update(
                            lc_start=rng.uniform(self.t0, self.duration),
                            lc_target=target,
                            lc_duration=rng.uniform(3.0, 5.0),
                        )
                self.builder.add(kind, IDM, s, d, v, direction, v_des=v, **params)
            s += v * rng.uniform(*cfg.traffic_gap_s) + length + 2.0

    def _neighbour_lane(self, d: float) -> float | None:
        road = self.road
        options = [
            road.fwd_lane(i)
            for i in range(road.lanes_fwd)
            if abs(abs(road.fwd_lane(i) - d) - road.lane_width) < 1e-6
        ]
        return options[int(self.rng.integers(len(options)))] if options else None

    def _pedestrians(self) -> None:
        cfg, rng, road = self.cfg, self.rng, self.road
        length = self.v_e * (self.duration - self.t0) + 180.0
        sides = [road.right_sidewalk, road.left_sidewalk]
        if road.layout == "unstructured":  # people walk on the road's edges
            sides = [rng.uniform(-0.6, 0.3), road.left_edge - rng.uniform(-0.3, 0.6)]
        for d_side in sides:
            for _ in range(int(rng.poisson(cfg.sidewalk_peds_per_100m * length / 100.0))):
                s = self.s_e0 - 30.0 + rng.uniform(0.0, length)
                d = d_side + rng.uniform(-0.3, 0.3)
                r = rng.random()
                if r < 0.2:
                    self.builder.add(PED, STATIC, s, d, psi=rng.uniform(-math.pi, math.pi))
                elif r < 0.85 or road.layout == "unstructured":
                    direction = 1 if rng.random() < 0.5 else -1
                    kind = BICYCLE if road.layout == "unstructured" and r > 0.85 else PED
                    v = rng.uniform(0.8, 1.6) if kind == PED else rng.uniform(3.0, 5.0)
                    self.builder.add(kind, WALKER, s, d, v, direction)
                else:  # a cyclist on the sidewalk
                    direction = 1 if rng.random() < 0.5 else -1
                    self.builder.add(BICYCLE, WALKER, s, d, rng.uniform(3.0, 5.0), direction)

    def _parked(self) -> None:
        cfg, rng, road = self.cfg, self.rng, self.road
        d = road.right_kerb / 2 if road.parking else -1.2
        length = self.v_e * (self.duration - self.t0) + 180.0
        for _ in range(int(rng.poisson(cfg.parked_per_100m * length / 100.0))):
            kind = MOTO if road.layout == "unstructured" and rng.random() < 0.3 else CAR
            s = self.s_e0 - 30.0 + rng.uniform(0.0, length)
            self.builder.add(kind, STATIC, s, d, psi=0.0 if rng.random() < 0.8 else math.pi)

    def statics(self) -> StaticObjects:
        cfg = self.cfg
        s_hi = self.ego_s(self.duration) + cfg.max_range_m + 20.0
        light_share = cfg.roadside_light_share if self.road.layout != "unstructured" else 0.05
        return roadside_objects(
            self.road, (self.s_e0 - 20.0, s_hi), cfg.roadside_spacing_m, light_share, self.rng
        )

    def agents(self) -> AgentTable:
        table = self.builder.build()
        if len(table) <= self.cfg.max_agents:
            return table
        # Keep the ego and the scenario's actors, then the background nearest the ego.
        protected = np.zeros(len(table), dtype=bool)
        protected[self.protected] = True
        distance = np.abs(table.s - self.ego_s(0.0)) + np.where(protected, -1e9, 0.0)
        keep = np.sort(np.argsort(distance, kind="stable")[: self.cfg.max_agents])
        return table.take(keep)


_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def mix_points(offset: float, index: np.ndarray) -> np.ndarray:
    """Stratified class points ``frac(offset + index * (sqrt(5) - 1) / 2)`` (a Weyl sequence).

    Consecutive episodes spread evenly over ``[0, 1)`` (discrepancy ``O(log n / n)``), so any run
    of episodes has the configured conflict and outcome shares up to a few episodes instead of
    binomial scatter; the positive ratio then varies mainly through the physics of each conflict.
    """
    return np.mod(offset + np.asarray(index, dtype=np.float64) * _GOLDEN, 1.0)


def _make_road(layout: str, cfg: SimConfig, rng: np.random.Generator) -> Road:
    curvature = rng.uniform(-cfg.max_curvature, cfg.max_curvature)
    if layout == "highway":
        lo, hi = cfg.highway_lanes
        return Road(layout, curvature, int(rng.integers(lo, hi + 1)), 0)
    if layout == "unstructured":
        return Road(layout, curvature, 1, 1, lane_width=rng.uniform(3.3, 4.5))
    lo, hi = cfg.urban_lanes
    lanes = int(rng.integers(lo, hi + 1))
    parking = rng.random() < 0.6
    if layout == "junction":  # straight, with the cross road somewhere ahead
        return Road(layout, 0.0, lanes, lanes, parking=parking, junction_s=rng.uniform(25, 110))
    return Road(layout, curvature, lanes, lanes, parking=parking)


def build_episode(
    cfg: SimConfig, rng: np.random.Generator, kept_steps: int, mix_u: float
) -> EpisodeSetup:
    """Draw one episode's world from the physics stream ``rng``.

    Args:
        cfg (SimConfig): the domain.
        rng (np.random.Generator): this episode's physics stream.
        kept_steps (int): steps that will be observed; conflicts are timed inside them.
        mix_u (float): the episode's point in ``[0, 1)`` that picks its scenario class
            (conflict or not, unresolved or not); see :func:`mix_points`.
    """
    layout = choose(rng, cfg.layout_mix)
    road = _make_road(layout, cfg, rng)
    ep = _Episode(cfg, rng, kept_steps)
    v_e = rng.uniform(*(cfg.highway_speed if layout == "highway" else cfg.urban_speed))
    lane = 0 if layout == "unstructured" else int(rng.integers(road.lanes_fwd))
    ep.add_ego(road, road.fwd_lane(lane), v_e)
    scenario, outcome = ep.draw_scenario(mix_u)
    ep.set_attention(attentive=outcome != "unresolved")
    t_c = math.nan
    if scenario != "none":
        t_c = rng.uniform(*cfg.conflict_time_frac) * ep.duration
        getattr(ep, scenario)(t_c, outcome)
    else:
        if rng.random() < cfg.safe_lane_change_share:
            ep.safe_lane_change()
        if rng.random() < 0.5:
            ep.lead_follow()
    ep.background()
    meta = {"layout": ep.road.layout, "curvature": ep.road.curvature}
    return EpisodeSetup(ep.road, ep.agents(), ep.statics(), scenario, outcome, t_c, v_e, meta)
