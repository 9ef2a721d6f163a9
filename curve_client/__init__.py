"""Clients of the CURVE service: they speak HTTP to a running server and import no server code."""
