"""Scripted reach suites: task files, running them, the CI gate, baselines and reports."""
