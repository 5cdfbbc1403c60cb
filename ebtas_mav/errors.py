"""The few exceptions a user can cause.  The CLI prints their message in one line and exits non-zero."""
from __future__ import annotations


class EbtasError(Exception):
    """Base class: an error whose message is meant for the user (no traceback)."""

    exit_code = 1


class ScenarioError(EbtasError, ValueError):
    """A malformed or impossible scenario file; the message names the file, the field and the value."""

    exit_code = 2


class AssignmentError(EbtasError, ValueError):
    """A task assignment that cannot be made (more UAVs than points, capacity too small, unknown strategy)."""

    exit_code = 2


class SegmentInfeasibleError(EbtasError):
    """A leg whose data cannot be processed, or whose solve failed; names the leg (from, to), Q and the bound."""

    exit_code = 3


class PlanFileError(EbtasError, ValueError):
    """A malformed plan.json."""

    exit_code = 2
