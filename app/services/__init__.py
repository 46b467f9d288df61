"""What the routes and the CLI call: submitting, and reading jobs, results and EC records.

Every lookup by id goes through ``lookup.get_or_raise`` so that access rules added later (tenancy)
have one place to live.
"""
