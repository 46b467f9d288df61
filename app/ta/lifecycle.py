"""The life cycle of a family case after its correlation: every state, every step and who takes it.

  correlated: the worker's EC record (the verdict and the family's signed draw)
      │
      ├──▶ confirmed ──accept_declared (authority)──▶ declared_value_accepted ────────────────┐
      │                                                                                       │
      ├──▶ not_confirmed ──accept_correlation (manufacturer)──▶ correlation_value_accepted ───┤
      │          │                                                                            │
      │          └──request_test (manufacturer)──▶ physical_test_requested                    │
      │                                                 │ record_test (authority)             │
      │                                                 ▼                                     │
      └──▶ sampled ──record_test (authority)──▶ physical_test_recorded ◀─┐                    │
                                                 │            │          │ correct_test       │
                                                 │            └──────────┘ (authority, reason)│
                                                 └──close (authority)──▶ closed ◀─────────────┘

A correlation record puts the case in ``confirmed``, ``not_confirmed`` (also when the model failed its
quality limits) or ``sampled`` (the family's draw fell in the sampled range: it is tested whatever the
correlation said). The draw is the family's one signed draw (``app.ta.sampling``): no step re-rolls it.
``request_test`` asks for a test of every vehicle whose declared value was not confirmed; the case stays
``physical_test_requested`` until each has one. A sampled case tests the vehicle its draw names
(``app.ta.policy.tested_vehicle``). A vehicle is tested once: a second test is a correction
(``correct_test``, with a reason). Each step is one transaction that writes a new signed record chained
to the family's previous one and pointing to its first EC record, which never changes
(``app.ta.records.build_step_record``). A later correlation of the family (a corrected input) starts the
case again from its own verdict; the earlier records stay in the time line.
"""

from __future__ import annotations

from dataclasses import dataclass

from app.security import AUTHORITY, MANUFACTURER

CONFIRMED = "confirmed"
NOT_CONFIRMED = "not_confirmed"
SAMPLED = "sampled"
DECLARED_VALUE_ACCEPTED = "declared_value_accepted"
CORRELATION_VALUE_ACCEPTED = "correlation_value_accepted"
PHYSICAL_TEST_REQUESTED = "physical_test_requested"
PHYSICAL_TEST_RECORDED = "physical_test_recorded"
CLOSED = "closed"
CORRELATED = "correlated"  # the step of a correlation record


@dataclass(frozen=True)
class Step:
    role: str
    from_states: tuple[str, ...]
    to_state: str
    description: str


STEPS: dict[str, Step] = {
    "accept_declared": Step(
        AUTHORITY, (CONFIRMED,), DECLARED_VALUE_ACCEPTED, "accept the confirmed declared values"
    ),
    "accept_correlation": Step(
        MANUFACTURER, (NOT_CONFIRMED,), CORRELATION_VALUE_ACCEPTED, "take the correlation values as official"
    ),
    "request_test": Step(
        MANUFACTURER, (NOT_CONFIRMED,), PHYSICAL_TEST_REQUESTED, "ask for a physical NEDC test"
    ),
    "record_test": Step(
        AUTHORITY, (SAMPLED, PHYSICAL_TEST_REQUESTED), PHYSICAL_TEST_RECORDED, "record a physical NEDC test"
    ),
    "correct_test": Step(
        AUTHORITY, (PHYSICAL_TEST_RECORDED,), PHYSICAL_TEST_RECORDED, "correct a recorded test, with a reason"
    ),
    "close": Step(
        AUTHORITY,
        (DECLARED_VALUE_ACCEPTED, CORRELATION_VALUE_ACCEPTED, PHYSICAL_TEST_RECORDED),
        CLOSED,
        "close the case with its official values",
    ),
}
# the steps taken through ``POST /cases/{family}/steps``; tests are recorded with their measurement
DECISIONS = ("accept_declared", "accept_correlation", "request_test", "close")


class StepRefused(Exception):
    """The step does not follow from the case's state (HTTP 409)."""


class WrongRole(Exception):
    """The rule names another role for this step (HTTP 403)."""


def state_after_correlation(overall: str, sampled: bool) -> str:
    if sampled:
        return SAMPLED
    return CONFIRMED if overall == CONFIRMED else NOT_CONFIRMED


def check_step(state: str, step: str, role: str) -> Step:
    """The step's rule when ``role`` may take it now, else ``WrongRole`` or ``StepRefused``."""
    rule = STEPS.get(step)
    if rule is None:
        raise StepRefused(f"step {step!r} is not one of {', '.join(STEPS)}")
    if role != rule.role:
        raise WrongRole(
            f"step {step!r} ({rule.description}) is taken by the {rule.role}, not by a key with role {role!r}"
        )
    if state not in rule.from_states:
        raise StepRefused(
            f"step {step!r} does not follow from state {state!r}; it follows from {', '.join(rule.from_states)}"
        )
    return rule


def next_steps(state: str) -> list[dict]:
    """The steps that follow from ``state``, with the role that takes each."""
    return [
        {"step": name, "role": rule.role, "description": rule.description}
        for name, rule in STEPS.items()
        if state in rule.from_states
    ]
