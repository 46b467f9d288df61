"""Imported last by the fork server (``app.process.forkserver``): once it has imported the libraries, their
objects are moved out of the cyclic collector's reach there, before any child is forked. A child's own
``app.process.memory.freeze_loaded_objects`` then collects only what the child made; otherwise that collection
traversed every inherited object (~0.3 s on a loaded machine) and wrote to each object's memory page,
copying the pages the child shared with the server."""

from app.process.memory import freeze_loaded_objects

freeze_loaded_objects()
