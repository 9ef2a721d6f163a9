"""Kinematic behaviour of road users, simulated for a batch of episodes at once.

Agents live in road coordinates ``(s, d)`` (see :mod:`curve_lab.sim.world`). Row 0 of every
episode is the ego. Behaviours:

- ``IDM``: car-following by the Intelligent Driver Model (Treiber et al., 2000)

  .. math::
      a = a_{max}\\Big[1 - \\big(\\tfrac{u}{v_0}\\big)^4 - \\big(\\tfrac{s^*}{g}\\big)^2\\Big],
      \\quad s^* = s_0 + \\max\\big(0, uT + \\tfrac{u\\,\\Delta v}{2\\sqrt{a_{max} b}}\\big)

  where :math:`u` is the speed, :math:`v_0` the desired speed, :math:`g` the bumper gap to the
  nearest agent ahead whose lateral extent, extrapolated ``anticipation`` seconds, overlaps the
  follower's corridor (so crossing pedestrians and cutting-in cars count before they arrive),
  :math:`\\Delta v` the closing speed, :math:`T` the time headway and :math:`b` the comfortable
  deceleration; clipped to ``[-b_max, a_max]``. The command is applied after a reaction delay
  ``tau`` (a distracted driver has a long one). Lane changes follow a smoothstep lateral profile;
  a background lane change starts only when the gaps in the target lane are acceptable (gap
  acceptance), a scripted one (cut-in) ignores them and may be aborted.
- ``CROSSER``: moves across the road (``d``) from ``cross_time`` at ``cross_speed``; with a finite
  ``cross_stop`` it yields, braking to a stop there.
- ``STATIC``: parked cars, waiting cross traffic, standing pedestrians.
- ``WALKER``: constant speed along the sidewalk.

Contact (any ego-footprint overlap, exact SAT test) is checked every step; on the first contact
with an agent the pair moves on with their momentum-weighted common velocity and decelerates to a
stop (inelastic crash), so the footprints stay in contact. Non-ego agents do not collide with one
another (IDM keeps them apart in practice); the labels only concern the ego.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from curve_core.features import CATEGORY_INDEX
from curve_lab.sim.collision import rect_corners, rects_intersect
from curve_lab.sim.world import road_to_world

# Kinds of road user: footprint (length, width), height, mass and the detector's category.
CAR, TRUCK, MOTO, BICYCLE, PED = range(5)
KIND_DIMS = np.array(
    [[4.5, 1.8, 1.5], [10.0, 2.5, 3.2], [2.2, 0.8, 1.5], [1.8, 0.6, 1.7], [0.5, 0.6, 1.75]]
)
KIND_MASS = np.array([1500.0, 12000.0, 250.0, 90.0, 75.0])
KIND_CATEGORY = np.array([CATEGORY_INDEX[c] for c in ("car", "car", "moto", "bicycle", "ped")])

IDM, CROSSER, STATIC, WALKER = range(4)

IDM_S0 = 2.0  # m, IDM jam distance s_0
CRASH_DECEL = 6.0  # m/s^2, deceleration of a crashed pair
YIELD_DECEL = 4.0  # m/s^2, a yielding crosser starts braking when it needs this much
CORRIDOR_MARGIN = 0.2  # m added to each side of a follower's corridor
LANE_CHANGE_MIN_SPEED = 3.0  # m/s; below it lateral progress slows in proportion
MAX_PENDING_S = 5.0  # a gap-checked lane change is given up this long after its wish time


@dataclass
class AgentTable:
    """One episode's agents, one row each (row 0 = ego); every field is an ``(A,)`` array.

    Times are seconds relative to the first kept step (negative = during warm-up); ``inf`` means
    "never" and ``nan`` "none".
    """

    kind: np.ndarray  # int64, CAR..PED
    behaviour: np.ndarray  # int64, IDM..WALKER
    s: np.ndarray  # initial position along the road
    d: np.ndarray  # initial lateral position
    speed: np.ndarray  # initial speed u >= 0 along the agent's direction
    direction: np.ndarray  # +1 with the road's s, -1 against it (oncoming)
    psi: np.ndarray  # heading relative to the road (rad)
    v_des: np.ndarray  # IDM desired speed
    headway: np.ndarray  # IDM time headway T
    a_max: np.ndarray
    b_comf: np.ndarray
    b_max: np.ndarray
    tau: np.ndarray  # reaction delay (s)
    anticipation: np.ndarray  # seconds of lateral extrapolation in the leader search
    lc_start: np.ndarray  # when a lane change is wished (inf: never)
    lc_target: np.ndarray  # its target d
    lc_duration: np.ndarray
    lc_gap_check: np.ndarray  # bool: wait for acceptable gaps (False: scripted cut-in)
    lc_abort: np.ndarray  # when a started lane change is aborted (inf: never)
    brake_time: np.ndarray  # sudden braking from this time (inf: never)
    brake_decel: np.ndarray
    cross_time: np.ndarray  # crossers start moving (inf: never)
    cross_speed: np.ndarray  # signed d-velocity of a crosser
    cross_stop: np.ndarray  # d where a yielding crosser stops (nan: it does not yield)
    wander_amp: np.ndarray  # lateral wander amplitude (unstructured roads)
    wander_freq: np.ndarray  # rad/s
    wander_phase: np.ndarray

    def __len__(self) -> int:
        return int(self.kind.shape[0])

    def take(self, index: np.ndarray) -> AgentTable:
        """The rows ``index`` (keep row 0 first to keep the ego)."""
        return AgentTable(**{f.name: getattr(self, f.name)[index] for f in fields(self)})


_DEFAULTS: dict[str, float] = {
    "psi": np.nan,  # filled from direction
    "v_des": np.nan,  # filled from speed
    "headway": 1.4,
    "a_max": 1.5,
    "b_comf": 2.5,
    "b_max": 8.0,
    "tau": 0.4,
    "anticipation": 1.0,
    "lc_start": np.inf,
    "lc_target": np.nan,
    "lc_duration": 4.0,
    "lc_gap_check": True,
    "lc_abort": np.inf,
    "brake_time": np.inf,
    "brake_decel": 0.0,
    "cross_time": np.inf,
    "cross_speed": 0.0,
    "cross_stop": np.nan,
    "wander_amp": 0.0,
    "wander_freq": 0.0,
    "wander_phase": 0.0,
}


class AgentBuilder:
    """Collects agents row by row (``add``) and builds an :class:`AgentTable`."""

    def __init__(self) -> None:
        self.rows: list[dict[str, float]] = []

    def add(
        self,
        kind: int,
        behaviour: int,
        s: float,
        d: float,
        speed: float = 0.0,
        direction: int = 1,
        **params: float,
    ) -> int:
        """Append one agent; ``params`` are other :class:`AgentTable` fields. Returns its row."""
        unknown = set(params) - set(_DEFAULTS)
        if unknown:
            raise ValueError(f"unknown agent parameters {sorted(unknown)}")
        row = dict(_DEFAULTS, kind=kind, behaviour=behaviour, s=s, d=d, speed=speed)
        row.update(direction=direction, **params)
        if np.isnan(row["psi"]):
            row["psi"] = 0.0 if direction > 0 else np.pi
        if np.isnan(row["v_des"]):
            row["v_des"] = max(speed, 0.5)
        self.rows.append(row)
        return len(self.rows) - 1

    def build(self) -> AgentTable:
        cols = {}
        for f in fields(AgentTable):
            col = np.array([row[f.name] for row in self.rows])
            if f.name in ("kind", "behaviour", "direction"):
                col = col.astype(np.int64)
            elif f.name == "lc_gap_check":
                col = col.astype(bool)
            else:
                col = col.astype(np.float64)
            cols[f.name] = col
        return AgentTable(**cols)


@dataclass
class SimResult:
    """Kept steps of a batch. ``B`` episodes, ``L`` kept steps, ``A`` agent rows (padded).

    Poses are world coordinates of each footprint centre; row 0 is the ego.
    """

    x: np.ndarray  # (B, L, A) float64
    y: np.ndarray  # (B, L, A) float64
    heading: np.ndarray  # (B, L, A) float64, radians
    contact: np.ndarray  # (B, L) bool, ego footprint intersects another agent's


def _smoothstep(p: np.ndarray) -> np.ndarray:
    p = np.clip(p, 0.0, 1.0)
    return p * p * (3.0 - 2.0 * p)


def _stack(tables: list[AgentTable]) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Pad tables to a common row count: padding rows are static, far away, inactive."""
    n = max(len(t) for t in tables)
    active = np.zeros((len(tables), n), dtype=bool)
    out: dict[str, np.ndarray] = {}
    for f in fields(AgentTable):
        first = getattr(tables[0], f.name)
        col = np.zeros((len(tables), n), dtype=first.dtype)
        for b, t in enumerate(tables):
            col[b, : len(t)] = getattr(t, f.name)
        out[f.name] = col
    for b, t in enumerate(tables):
        active[b, : len(t)] = True
        pad = slice(len(t), n)
        out["behaviour"][b, pad] = STATIC
        out["s"][b, pad] = 1e6 + 1e3 * np.arange(n - len(t))
        out["direction"][b, pad] = 1
        for name in ("v_des", "headway", "a_max", "b_comf", "b_max", "lc_duration"):
            out[name][b, pad] = 1.0
        for name in ("lc_start", "lc_abort", "brake_time", "cross_time"):
            out[name][b, pad] = np.inf
        out["lc_target"][b, pad] = np.nan
        out["cross_stop"][b, pad] = np.nan
    return out, active


class _Batch:
    """Mutable simulation state of a batch; arrays are ``(B, A)`` unless noted."""

    def __init__(self, tables: list[AgentTable], curvature: np.ndarray, dt: float) -> None:
        p, self.active = _stack(tables)
        self.p = p
        self.dt = dt
        self.curvature = np.asarray(curvature, dtype=np.float64)[:, None]  # (B, 1)
        dims = KIND_DIMS[p["kind"]]  # (B, A, 3)
        self.length, self.width = dims[..., 0], dims[..., 1]
        self.mass = KIND_MASS[p["kind"]]
        self.s = p["s"].copy()
        self.d_base = p["d"].copy()
        self.d = self.d_base + p["wander_amp"] * np.sin(p["wander_phase"])
        self.u = np.where(p["behaviour"] == IDM, p["speed"], 0.0)
        self.u = np.where(p["behaviour"] == WALKER, p["speed"], self.u)
        self.vd = np.zeros_like(self.s)
        self.psi = p["psi"].copy()
        self.is_idm = (p["behaviour"] == IDM) & self.active
        self.is_crosser = (p["behaviour"] == CROSSER) & self.active
        self.is_walker = (p["behaviour"] == WALKER) & self.active
        self.tau_steps = np.rint(p["tau"] / dt).astype(np.int64)
        self.buf_len = int(self.tau_steps.max()) + 1
        self.buf = np.zeros((*self.s.shape, self.buf_len))  # (B, A, K) delayed commands
        self.pending = np.isfinite(p["lc_start"]) & self.is_idm
        self.plan_active = np.zeros_like(self.active)
        self.plan_aborted = np.zeros_like(self.active)
        self.plan_p = np.zeros_like(self.s)
        self.plan_from = self.d_base.copy()
        self.plan_to = self.d_base.copy()
        self.plan_T = np.ones_like(self.s)
        self.crashed = np.zeros_like(self.active)
        self.crash_v = np.zeros((*self.s.shape, 2))  # (B, A, 2) road-frame (s, d) velocity
        self.stopped = np.zeros_like(self.active)  # crossers that have yielded
        self.idm_b, self.idm_i = np.nonzero(self.is_idm)  # (K,) rows that follow IDM
        self.diag = np.hypot(self.length, self.width)

    # --- geometry ------------------------------------------------------------------------------
    def pose(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x, y, theta = road_to_world(self.curvature, self.s, self.d)
        return x, y, theta + self.psi

    def road_velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """Velocity in road axes ``(v_s, v_d)``."""
        vs = np.where(self.is_crosser, 0.0, self.p["direction"] * self.u)
        vs = np.where(self.crashed, self.crash_v[..., 0], vs)
        return vs, self.vd

    def half_extents(self) -> tuple[np.ndarray, np.ndarray]:
        """Half extents of each footprint along ``s`` and ``d`` (axis-aligned hull)."""
        c, s = np.abs(np.cos(self.psi)), np.abs(np.sin(self.psi))
        return 0.5 * (c * self.length + s * self.width), 0.5 * (s * self.length + c * self.width)

    # --- one step ------------------------------------------------------------------------------
    def contact(self) -> np.ndarray:
        """``(B,)`` whether the ego touches any agent now; starts crash dynamics on a new hit.

        The exact test runs only on pairs whose circumscribed circles meet.
        """
        x, y, heading = self.pose()
        reach = 0.5 * (self.diag[:, :1] + self.diag)  # (B, A)
        near = (x - x[:, :1]) ** 2 + (y - y[:, :1]) ** 2 <= reach**2
        near[:, 0] = False
        near &= self.active
        b, j = np.nonzero(near)
        hit = np.zeros(self.s.shape, dtype=bool)
        if len(b):
            ego = rect_corners(x[b, 0], y[b, 0], heading[b, 0], self.length[b, 0], self.width[b, 0])
            other = rect_corners(
                x[b, j], y[b, j], heading[b, j], self.length[b, j], self.width[b, j]
            )
            hit[b, j] = rects_intersect(ego, other)
        new = hit & ~self.crashed
        new[:, 0] = False
        if new.any():
            self._crash(new[:, 1:])
        return hit.any(axis=1)

    def _crash(self, new: np.ndarray) -> None:
        vs, vd = self.road_velocity()
        vel = np.stack([vs, vd], axis=-1)  # (B, A, 2)
        for b in np.flatnonzero(new.any(axis=1)):
            j = int(np.argmax(new[b])) + 1
            m_e, m_j = self.mass[b, 0], self.mass[b, j]
            common = (m_e * vel[b, 0] + m_j * vel[b, j]) / (m_e + m_j)
            self.crashed[b, [0, j]] = True
            self.crash_v[b, [0, j]] = common

    def advance(self, n: int, t: float) -> None:
        """Move every agent from step ``n`` (time ``t``) to the next step."""
        dt = self.dt
        d_old = self.d
        u_old = self.u
        acc = self._idm_acceleration(n, t)
        driving = self.is_idm & ~self.crashed  # crashed agents follow _crashed_motion only
        self.u = np.where(driving, np.maximum(0.0, u_old + acc * dt), u_old)
        step = self.p["direction"] * 0.5 * (u_old + self.u) * dt
        self.s = np.where(driving | (self.is_walker & ~self.crashed), self.s + step, self.s)
        self._lateral(t)
        self._cross(t)
        self._crashed_motion()
        self.vd = (self.d - d_old) / dt
        vs, _ = self.road_velocity()
        steer = (self.is_idm | self.is_walker | self.is_crosser) & ~self.crashed
        steer &= np.hypot(vs, self.vd) > 0.5
        self.psi = np.where(steer, np.arctan2(self.vd, vs), self.psi)

    def _leader_gap(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest agent ahead in each IDM agent's corridor: ``(gap, lead speed, has_leader)``.

        Computed over the IDM rows only, each against every agent of its episode: ``(K, A)``.
        """
        b, i = self.idm_b, self.idm_i  # (K,)
        hs, hd = self.half_extents()
        direction = self.p["direction"][b, i][:, None]  # (K, 1)
        d_i, d_j = self.d[b, i][:, None], self.d[b]  # (K, 1), (K, A)
        far_d = np.where(self.plan_active[b, i], self.plan_to[b, i], self.d[b, i])[:, None]
        lo_i = np.minimum(d_i, far_d) - hd[b, i][:, None] - CORRIDOR_MARGIN
        hi_i = np.maximum(d_i, far_d) + hd[b, i][:, None] + CORRIDOR_MARGIN
        future = d_j + self.vd[b] * self.p["anticipation"][b, i][:, None]  # (K, A)
        lo_j = np.minimum(d_j, future) - hd[b]
        hi_j = np.maximum(d_j, future) + hd[b]
        along = direction * (self.s[b] - self.s[b, i][:, None])  # (K, A)
        cand = (lo_j <= hi_i) & (hi_j >= lo_i) & (along > 0) & self.active[b]
        cand[np.arange(len(i)), i] = False
        gap = np.where(cand, along - hs[b, i][:, None] - hs[b], np.inf)
        lead = np.argmin(gap, axis=1)  # (K,)
        vs, _ = self.road_velocity()
        g = np.full(self.s.shape, np.inf)
        v_lead = np.zeros(self.s.shape)
        g[b, i] = gap[np.arange(len(i)), lead]
        v_lead[b, i] = direction[:, 0] * vs[b, lead]
        return g, v_lead, np.isfinite(g)

    def _idm_acceleration(self, n: int, t: float) -> np.ndarray:
        p = self.p
        g, v_lead, has = self._leader_gap()
        u = self.u
        free = 1.0 - (u / p["v_des"]) ** 4
        dv = u - v_lead
        brake_term = u * dv / (2.0 * np.sqrt(p["a_max"] * p["b_comf"]))
        s_star = IDM_S0 + np.maximum(0.0, u * p["headway"] + brake_term)
        inter = np.where(has, (s_star / np.maximum(np.where(has, g, 1.0), 0.01)) ** 2, 0.0)
        acc = np.clip(p["a_max"] * (free - inter), -p["b_max"], p["a_max"])
        # Reaction delay: store the command, apply the one decided tau ago.
        self.buf[..., n % self.buf_len] = acc
        delayed = np.take_along_axis(self.buf, ((n - self.tau_steps) % self.buf_len)[..., None], 2)
        acc = np.where(n >= self.tau_steps, delayed[..., 0], 0.0)
        return np.where(t >= p["brake_time"], -p["brake_decel"], acc)

    def _gaps_acceptable(self, rows: np.ndarray) -> np.ndarray:
        """Gap acceptance for the lane changes wished by ``rows`` ``(B, A)`` bool.

        A gap is acceptable when the bumper gaps to everyone in the target lane exceed
        ``4 m + 0.6 s * u + 2 s * closing speed`` ahead and ``4 m + 0.8 s * u_f + 2 s * closing``
        behind (``u_f``: the follower's speed).
        """
        b, i = np.nonzero(rows)  # (K,)
        hs, hd = self.half_extents()
        direction = self.p["direction"][b, i][:, None]  # (K, 1)
        target = self.p["lc_target"][b, i][:, None]
        in_lane = np.abs(self.d[b] - target) < hd[b] + hd[b, i][:, None] + CORRIDOR_MARGIN
        in_lane &= self.active[b]
        in_lane[np.arange(len(i)), i] = False
        along = direction * (self.s[b] - self.s[b, i][:, None])  # (K, A)
        bumper = np.abs(along) - hs[b, i][:, None] - hs[b]
        vs, _ = self.road_velocity()
        u_j = direction * vs[b]  # others' speed along i's direction
        u_i = self.u[b, i][:, None]
        need_ahead = 4.0 + 0.6 * u_i + 2.0 * np.maximum(0.0, u_i - u_j)
        need_behind = 4.0 + 0.8 * u_j + 2.0 * np.maximum(0.0, u_j - u_i)
        need = np.where(along > 0, need_ahead, need_behind)
        ok = np.zeros_like(rows)
        ok[b, i] = ~(in_lane & (bumper < need)).any(axis=1)
        return ok

    def _lateral(self, t: float) -> None:
        p, dt = self.p, self.dt
        wish = self.pending & (t >= p["lc_start"]) & ~self.plan_active & ~self.crashed
        if wish.any():
            checked = wish & p["lc_gap_check"]
            start = (wish & ~p["lc_gap_check"]) | (
                self._gaps_acceptable(checked) if checked.any() else False
            )
            self.plan_active |= start
            self.plan_p = np.where(start, 0.0, self.plan_p)
            self.plan_from = np.where(start, self.d_base, self.plan_from)
            self.plan_to = np.where(start, p["lc_target"], self.plan_to)
            self.plan_T = np.where(start, p["lc_duration"], self.plan_T)
            self.pending &= ~start & (t < p["lc_start"] + MAX_PENDING_S)
        abort = self.plan_active & ~self.plan_aborted & (t >= p["lc_abort"])
        if abort.any():
            back = self.plan_from
            self.plan_from = np.where(abort, self.d_base, self.plan_from)
            self.plan_to = np.where(abort, back, self.plan_to)
            self.plan_p = np.where(abort, 0.0, self.plan_p)
            self.plan_T = np.where(abort, 1.5, self.plan_T)
            self.plan_aborted |= abort
        go = self.plan_active & ~self.crashed
        rate = np.minimum(1.0, self.u / LANE_CHANGE_MIN_SPEED) * dt / self.plan_T
        self.plan_p = np.where(go, self.plan_p + rate, self.plan_p)
        planned = self.plan_from + (self.plan_to - self.plan_from) * _smoothstep(self.plan_p)
        self.d_base = np.where(go, planned, self.d_base)
        self.plan_active &= ~(self.plan_p >= 1.0)
        wander = p["wander_amp"] * np.sin(p["wander_freq"] * (t + dt) + p["wander_phase"])
        self.d = np.where(self.is_idm & ~self.crashed, self.d_base + wander, self.d)

    def _cross(self, t: float) -> None:
        p, dt = self.p, self.dt
        moving = self.is_crosser & (t >= p["cross_time"]) & ~self.crashed & ~self.stopped
        if not moving.any():
            return
        sign = np.sign(p["cross_speed"])
        u = np.where(self.u > 0, self.u, np.abs(p["cross_speed"]))
        remaining = np.where(np.isnan(p["cross_stop"]), np.inf, (p["cross_stop"] - self.d) * sign)
        brake = remaining <= u * u / (2 * YIELD_DECEL) + 0.05
        decel = np.where(brake, u * u / (2 * np.maximum(remaining, 0.05)), 0.0)
        u_new = np.maximum(0.0, u - decel * dt)
        u_new = np.where(remaining <= 0.05, 0.0, u_new)
        self.u = np.where(moving, u_new, self.u)
        self.d = np.where(moving, self.d + sign * 0.5 * (u + u_new) * dt, self.d)
        self.d_base = np.where(moving, self.d, self.d_base)
        self.stopped |= moving & (u_new == 0.0)  # a crosser that yielded stays put

    def _crashed_motion(self) -> None:
        if not self.crashed.any():
            return
        v = self.crash_v
        speed = np.linalg.norm(v, axis=-1)  # (B, A)
        scale = np.maximum(0.0, speed - CRASH_DECEL * self.dt) / np.maximum(speed, 1e-9)
        v_new = v * scale[..., None]
        mean = 0.5 * (v + v_new)
        c = self.crashed
        self.s = np.where(c, self.s + mean[..., 0] * self.dt, self.s)
        self.d = np.where(c, self.d + mean[..., 1] * self.dt, self.d)
        self.d_base = np.where(c, self.d, self.d_base)
        self.u = np.where(c, 0.0, self.u)
        self.crash_v = np.where(c[..., None], v_new, v)


def simulate(
    tables: list[AgentTable],
    curvature: np.ndarray,
    warmup_steps: int,
    kept_steps: int,
    dt: float,
) -> SimResult:
    """Run a batch of episodes: ``warmup_steps`` unobserved, then ``kept_steps`` recorded.

    Args:
        tables (list[AgentTable]): ``B`` episodes' agents, row 0 the ego.
        curvature (np.ndarray): ``(B,)`` road curvature of each episode.
        warmup_steps (int): steps simulated before the first kept step (time ``0``).
        kept_steps (int): steps recorded, at times ``k * dt``.
        dt (float): step length in seconds.

    Returns:
        :class:`SimResult` with ``(B, kept_steps, A)`` poses and ``(B, kept_steps)`` contact.
    """
    batch = _Batch(tables, curvature, dt)
    B, A = batch.s.shape
    xs = np.empty((B, kept_steps, A))
    ys = np.empty((B, kept_steps, A))
    hs = np.empty((B, kept_steps, A))
    contact = np.zeros((B, kept_steps), dtype=bool)
    for n in range(warmup_steps + kept_steps):
        t = (n - warmup_steps) * dt
        hit = batch.contact()
        k = n - warmup_steps
        if k >= 0:
            contact[:, k] = hit
            xs[:, k], ys[:, k], hs[:, k] = batch.pose()
        if k < kept_steps - 1:
            batch.advance(n, t)
    return SimResult(xs, ys, hs, contact)
