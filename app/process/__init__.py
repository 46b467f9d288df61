"""The service's process plumbing: the fork server that starts worker and submission processes, what they
set and freeze at start, the threads that repeat work in them, and what ``/proc`` tells about them."""
