"""The resolved-rate law, its guards, the closed loop, metrics and the ``rrc`` command line."""
