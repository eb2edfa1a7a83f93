"""``physmodpo train generator`` (issue 4; being written)."""

from .common import CLIError, domain_errors


@domain_errors
def generator() -> None:
    """Not available yet."""
    raise CLIError("physmodpo train generator is not available yet")
