"""The ``omnicontrol`` generator (issue 4; being written)."""
