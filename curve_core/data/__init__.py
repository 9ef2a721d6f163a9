"""Real-data adapters (DoTA annotations)."""

from curve_core.data.dota import CATEGORY_MAP, DotaClip, load_clip, load_clips, load_index

__all__ = ["CATEGORY_MAP", "DotaClip", "load_clip", "load_clips", "load_index"]
