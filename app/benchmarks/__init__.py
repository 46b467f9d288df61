"""Benchmarks that print figures, never tests: ``co2ta bench`` (``model``, with ``inputs``), the service's
submission latency and jobs per minute (``python -m app.benchmarks.service``) and its closed-loop load
(``python -m app.benchmarks.load``)."""
