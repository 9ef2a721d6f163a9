"""The CURVE inference service: a FastAPI app over a ``curve_core`` checkpoint (SPEC §4)."""
