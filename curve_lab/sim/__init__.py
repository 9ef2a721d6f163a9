"""The driving-risk benchmark generator: kinematic traffic, a pinhole camera, detector noise.

Three fixed domains (presets), documented in ``docs/benchmark.md``::

    from curve_lab.sim import get_preset, generate_sequences
    seqs = generate_sequences(get_preset("source", seed=0))  # 1043 x 10 frames, ~14% positive
"""

from curve_lab.sim.config import (
    CONFLICTS,
    GENERATOR_VERSION,
    LAYOUTS,
    PRESETS,
    SimConfig,
    get_preset,
)
from curve_lab.sim.generate import (
    Episode,
    LabelledSequence,
    Trajectory,
    generate_episodes,
    generate_sequences,
    sample_windows,
    window_label,
)
from curve_lab.sim.observe import WEATHERS

__all__ = [
    "CONFLICTS",
    "GENERATOR_VERSION",
    "LAYOUTS",
    "PRESETS",
    "WEATHERS",
    "Episode",
    "LabelledSequence",
    "SimConfig",
    "Trajectory",
    "generate_episodes",
    "generate_sequences",
    "get_preset",
    "sample_windows",
    "window_label",
]
