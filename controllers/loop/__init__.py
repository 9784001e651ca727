"""The closed loop in MuJoCo: one reach, its metrics and events, and planned reaches."""
