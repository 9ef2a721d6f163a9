"""A behavioural test suite for the risk model (minimum functionality, invariance, direction).

Its scenes come from a small scenario builder of its own (:mod:`curve_lab.behaviour.scenes`),
never from the benchmark generator, so a checkpoint is judged on scenes it was not trained on.
"""
