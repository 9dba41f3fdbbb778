"""evla-sim."""
