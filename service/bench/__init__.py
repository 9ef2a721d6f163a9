"""Reference servers for ``make bench``: the framework ceiling and the naive baseline.

They share the service's request and response schemas, so the benchmark compares the same wire
work; neither is part of the served application.
"""
