"""Controllers bound to a robot: the resolved-rate presets and the peers (mink, pink, servo)."""
