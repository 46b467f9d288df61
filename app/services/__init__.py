"""What the routes and the CLI call: submitting, and reading jobs, results and EC records.

Every lookup by id goes through ``lookup.get_or_raise`` with the caller's principal, which applies the
tenancy rule (``app.security.scope``) in one place.
"""
