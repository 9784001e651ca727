"""The resolved-rate law: task, SVD, inverse policies, null space, guards, one compiled step.

Pure functions on arrays; ``resolved_rate.py`` reads top to bottom. Nothing here knows a
simulator or a file.
"""
