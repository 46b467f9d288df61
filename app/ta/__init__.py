"""Type-approval logic: the verdict policy, the family draw, signed EC records and their delivery."""
