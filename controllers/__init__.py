"""rrc: a resolved-rate arm controller you can see and bound near singularities."""

from rrc.law import kernel_cache

kernel_cache.install()  # cached kernels are stamped with every kernel source, not their own
