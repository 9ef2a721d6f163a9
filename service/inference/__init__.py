"""Inference, in three parts that know nothing of storage: input preparation (:mod:`.inputs`),
the model and its batched worker (:mod:`.runner`, :mod:`.worker`), and monitoring
(:mod:`.monitor`). :class:`service.engine.Engine` composes them for the routes."""
