"""Rerun recordings of reaches: the signals, the arm in 3D, the events, the blueprint."""
