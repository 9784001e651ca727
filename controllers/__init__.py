"""The resolved-rate law, its guards, the closed loop, metrics and the ``rrc`` command line."""

from controllers import kernel_cache

kernel_cache.install()  # cached kernels are stamped with every kernel source, not their own
