"""Episodes, labelled sequences and windows: the generator's public entry points.

Episode ``i`` of a config is a pure function of ``(cfg, i, kept steps)``: it gets two random
streams from ``SeedSequence([cfg.seed, kept_steps, i, stream])``, one for the physics (road,
scenario, traffic, furniture) and one for the observation (camera mount, weather, cue, detector
noise). Changing an observation knob therefore never changes the physics.

Labels: a window whose frames are steps ``[start, end]`` is positive when the ego's footprint
intersects another agent's footprint at any step in ``[start, end + horizon_steps]``.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from curve_core.features import Frame
from curve_lab.sim.agents import KIND_CATEGORY, KIND_DIMS, SimResult, simulate
from curve_lab.sim.camera import Camera
from curve_lab.sim.config import SimConfig
from curve_lab.sim.observe import WEATHERS, Scene, draw, observe
from curve_lab.sim.scenarios import EpisodeSetup, build_episode, choose, mix_points
from curve_lab.sim.world import road_to_world

logger = logging.getLogger(__name__)

_PHYSICS, _OBSERVATION = 0, 1
STATIC_TRACK_OFFSET = 1000  # track ids: agents keep their row index, static objects 1000 + m


@dataclass
class Trajectory:
    """World footprints of an episode's agents; row 0 is the ego. ``L`` steps, ``A`` agents."""

    x: np.ndarray  # (L, A) float64, footprint centre
    y: np.ndarray  # (L, A) float64
    heading: np.ndarray  # (L, A) float64, radians
    length: np.ndarray  # (A,) float64
    width: np.ndarray  # (A,) float64
    category: np.ndarray  # (A,) int64 index into curve_core.features.CATEGORIES


@dataclass
class Episode:
    """One simulated run at 10 Hz.

    ``frames[k]`` is step ``k`` (``frame_index = k``, ``timestamp = k * dt``); ``contact`` is a
    ``bool`` array ``(steps,)``, true where the ego's footprint touches another agent's.
    """

    frames: list[Frame]
    contact: np.ndarray
    meta: dict[str, Any]
    trajectory: Trajectory | None = None


@dataclass
class LabelledSequence:
    """Consecutive frames of one episode with its collision label (0/1)."""

    frames: list[Frame]
    label: int
    meta: dict[str, Any] = field(default_factory=dict)


def window_label(contact: np.ndarray, start: int, end: int, horizon_steps: int) -> int:
    """1 if ``contact`` is true anywhere in steps ``[start, end + horizon_steps]``."""
    return int(np.asarray(contact[start : end + 1 + horizon_steps]).any())


def _streams(cfg: SimConfig, kept: int, index: int) -> tuple[np.random.Generator, ...]:
    return tuple(
        np.random.default_rng(np.random.SeedSequence([cfg.seed, kept, index, stream]))
        for stream in (_PHYSICS, _OBSERVATION)
    )


def _camera(cfg: SimConfig, rng: np.random.Generator) -> Camera:
    return Camera(
        width=cfg.image_width,
        height=cfg.image_height,
        hfov_deg=rng.uniform(*cfg.camera_hfov_deg),
        height_m=rng.uniform(*cfg.camera_height_m),
        pitch_deg=rng.uniform(*cfg.camera_pitch_deg),
        roll_deg=rng.uniform(*cfg.camera_roll_deg),
        forward_m=rng.uniform(*cfg.camera_forward_m),
    )


def _scene(setup: EpisodeSetup, sim: SimResult, b: int) -> tuple[Scene, Trajectory]:
    """World geometry of episode ``b`` of a simulated chunk (padding rows removed)."""
    a = len(setup.agents)
    xs, ys, hs = sim.x[b, :, :a], sim.y[b, :, :a], sim.heading[b, :, :a]  # (L, A)
    kinds = setup.agents.kind
    st = setup.statics
    sx, sy, sh = road_to_world(setup.road.curvature, st.s, st.d)  # (M,)
    steps = xs.shape[0]
    agent_dims = KIND_DIMS[kinds]
    scene = Scene(
        ego_x=xs[:, 0],
        ego_y=ys[:, 0],
        ego_heading=hs[:, 0],
        x=np.concatenate([xs[:, 1:], np.broadcast_to(sx, (steps, len(st)))], axis=1),
        y=np.concatenate([ys[:, 1:], np.broadcast_to(sy, (steps, len(st)))], axis=1),
        heading=np.concatenate([hs[:, 1:], np.broadcast_to(sh, (steps, len(st)))], axis=1),
        dims=np.concatenate(
            [agent_dims[1:], np.stack([st.length, st.width, st.height], axis=1)], axis=0
        ),
        z0=np.concatenate([np.zeros(a - 1), st.z0]),
        category=np.concatenate([KIND_CATEGORY[kinds[1:]], st.category]),
        track_id=np.concatenate([np.arange(1, a), STATIC_TRACK_OFFSET + np.arange(len(st))]),
        occluder=np.concatenate([np.ones(a - 1, dtype=bool), np.zeros(len(st), dtype=bool)]),
    )
    traj = Trajectory(  # copies: a view would keep the whole chunk's arrays alive
        xs.copy(), ys.copy(), hs.copy(), agent_dims[:, 0], agent_dims[:, 1], KIND_CATEGORY[kinds]
    )
    return scene, traj


def _chunks(n: int, size: int) -> Iterator[range]:
    for lo in range(0, n, size):
        yield range(lo, min(n, lo + size))


def _run(cfg: SimConfig, num: int, kept: int, render: np.ndarray, keep_traj: bool) -> list[Episode]:
    """Simulate and observe ``num`` episodes of ``kept`` steps; frames for ``render`` steps."""
    episodes: list[Episode] = []
    offset = np.random.default_rng(np.random.SeedSequence([cfg.seed, kept])).random()
    for chunk in _chunks(num, cfg.chunk_size):
        streams = [_streams(cfg, kept, i) for i in chunk]
        mix_u = mix_points(offset, np.array(chunk))
        setups = [
            build_episode(cfg, phys, kept, float(u))
            for (phys, _), u in zip(streams, mix_u, strict=True)
        ]
        sim = simulate(
            [s.agents for s in setups],
            np.array([s.road.curvature for s in setups]),
            cfg.warmup_steps,
            kept,
            cfg.dt,
        )
        for b, (i, setup, (_, obs_rng)) in enumerate(zip(chunk, setups, streams, strict=True)):
            scene, traj = _scene(setup, sim, b)
            ep = _observe(cfg, i, setup, scene, sim.contact[b].copy(), obs_rng, render)
            ep.trajectory = traj if keep_traj else None
            episodes.append(ep)
    return episodes


def _observe(
    cfg: SimConfig,
    index: int,
    setup: EpisodeSetup,
    scene: Scene,
    contact: np.ndarray,
    rng: np.random.Generator,
    render: np.ndarray,
) -> Episode:
    """Draw the episode's environment from its observation stream ``rng`` and render it."""
    camera = _camera(cfg, rng)
    weather = WEATHERS[choose(rng, cfg.weather_mix)]
    risky = bool(contact.any())
    cue = bool(rng.random() < (cfg.cue_p_risky if risky else cfg.cue_p_safe))
    draws = draw(rng, len(contact), scene.x.shape[1], weather, cue, cfg)
    frames = observe(scene, camera, weather, draws, render, cfg)
    hits = np.flatnonzero(contact)
    meta = {
        "preset": cfg.name,
        "seed": cfg.seed,
        "episode_id": index,
        "scenario": setup.scenario,
        "outcome": setup.outcome,
        "conflict_time": None if np.isnan(setup.conflict_time) else setup.conflict_time,
        "weather": weather.name,
        "night": weather.night,
        "cue": cue,
        "contact_step": int(hits[0]) if len(hits) else -1,
        "ego_speed": setup.ego_speed,
        "num_agents": len(setup.agents),
        "camera": {
            "hfov_deg": camera.hfov_deg,
            "height_m": camera.height_m,
            "pitch_deg": camera.pitch_deg,
            "roll_deg": camera.roll_deg,
            "forward_m": camera.forward_m,
        },
        **setup.meta,
    }
    return Episode(frames, contact, meta)


def generate_episodes(
    cfg: SimConfig, num_episodes: int | None = None, steps: int | None = None
) -> list[Episode]:
    """Simulate long episodes (one frame per 10 Hz step) for window sampling.

    Args:
        cfg (SimConfig): the domain.
        num_episodes (int, optional): how many (default: ``cfg.num_sequences``).
        steps (int, optional): kept steps per episode (default: ``cfg.episode_steps``).

    Returns:
        ``num_episodes`` :class:`Episode`: ``frames`` (``steps`` of them), ``contact`` ``bool``
        ``(steps,)``, ``meta``, and the world ``trajectory`` (``(steps, A)`` ``float64`` poses).
    """
    num = cfg.num_sequences if num_episodes is None else num_episodes
    kept = cfg.episode_steps if steps is None else steps
    episodes = _run(cfg, num, kept, np.arange(kept), keep_traj=True)
    _log_summary(cfg, "episodes", [int(e.contact.any()) for e in episodes], episodes)
    return episodes


def generate_sequences(cfg: SimConfig) -> list[LabelledSequence]:
    """``cfg.num_sequences`` labelled sequences of ``cfg.window`` frames (the training set form).

    Each is the first ``window`` steps of its own episode of ``window + horizon_steps`` kept steps
    (identical to ``sample``-ing that window from ``generate_episodes(cfg, steps=window +
    horizon_steps)``); its label covers the window and the horizon after it.
    """
    kept = cfg.window + cfg.horizon_steps
    episodes = _run(cfg, cfg.num_sequences, kept, np.arange(cfg.window), keep_traj=False)
    seqs = [_window(ep, 0, cfg.window - 1, cfg.horizon_steps) for ep in episodes]
    _log_summary(cfg, "sequences", [s.label for s in seqs], episodes)
    return seqs


def _window(ep: Episode, start: int, end: int, horizon_steps: int) -> LabelledSequence:
    label = window_label(ep.contact, start, end, horizon_steps)
    meta = dict(ep.meta, start=start, end=end, length=end - start + 1, horizon_steps=horizon_steps)
    return LabelledSequence(list(ep.frames[start : end + 1]), label, meta)


def sample_windows(
    episodes: Sequence[Episode],
    window: int = 10,
    horizon_steps: int = 10,
    rng: np.random.Generator | None = None,
    min_len: int = 1,
    per_episode: int = 1,
) -> list[LabelledSequence]:
    """Random windows of ``min_len..window`` consecutive frames from each episode.

    Shorter windows are what a service holds while its window fills. A window's last step is
    drawn so that the label's horizon lies inside the episode.

    Args:
        episodes (Sequence[Episode]): from :func:`generate_episodes`.
        window (int, optional): the longest window (default: 10).
        horizon_steps (int, optional): label horizon after the last frame (default: 10).
        rng (np.random.Generator, optional): offsets and lengths (default: ``default_rng(0)``).
        min_len (int, optional): the shortest window (default: 1; ``window`` for full ones).
        per_episode (int, optional): windows drawn per episode (default: 1).

    Returns:
        ``LabelledSequence`` list; ``meta`` adds ``start``, ``end`` and ``length``.
    """
    if not 1 <= min_len <= window:
        raise ValueError(f"need 1 <= min_len <= window, got min_len={min_len}, window={window}")
    rng = np.random.default_rng(0) if rng is None else rng
    out = []
    for ep in episodes:
        steps = len(ep.frames)
        longest = min(window, steps - horizon_steps)
        if longest < min_len:
            logger.warning("episode %s too short for a window: skipped", ep.meta.get("episode_id"))
            continue
        for _ in range(per_episode):
            length = int(rng.integers(min_len, longest + 1))
            end = int(rng.integers(length - 1, steps - horizon_steps))
            out.append(_window(ep, end - length + 1, end, horizon_steps))
    return out


def _log_summary(cfg: SimConfig, what: str, labels: list[int], episodes: list[Episode]) -> None:
    if not logger.isEnabledFor(logging.INFO) or not labels:
        return
    dets = [len(f.detections) for e in episodes for f in e.frames]
    logger.info(
        "%s: %d %s, positive ratio %.3f, cue rate %.3f, %.1f detections/frame",
        cfg.name,
        len(labels),
        what,
        float(np.mean(labels)),
        float(np.mean([e.meta["cue"] for e in episodes])),
        float(np.mean(dets)) if dets else 0.0,
    )
