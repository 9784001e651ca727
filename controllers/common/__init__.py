"""The bottom layer: what every other layer uses (errors, atomic file writes)."""
