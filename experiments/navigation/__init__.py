"""Closed-loop navigation commands: ``compare``, ``demo``, ``train``, ``evaluate``, and the episode they share."""
