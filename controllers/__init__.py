"""The resolved-rate law, its guards, the closed loop, metrics and the ``rrc`` command line."""

from controllers import kernel_cache

kernel_cache.refresh()  # cached kernels compiled from older sources are dropped
