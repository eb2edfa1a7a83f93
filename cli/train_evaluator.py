"""``physmodpo train evaluator`` (issue 4; being written)."""

from .common import CLIError, domain_errors


@domain_errors
def evaluator() -> None:
    """Not available yet."""
    raise CLIError("physmodpo train evaluator is not available yet")
