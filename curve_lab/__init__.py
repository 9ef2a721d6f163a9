"""The research lab: the benchmark generator, the DoTA adapter, training, evaluation and reports.

It builds on the inference core (:mod:`curve_core`) and is never imported by it or by the
service; it needs the ``train`` extra (scikit-learn) and, for plots, the ``plot`` extra.
"""
