"""The durable job queue (the ``jobs`` table) and the worker processes that drain it."""
