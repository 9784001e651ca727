"""Peer controllers: what other stacks do, on our loop and our measurements.

- ``mink``: ``mink.solve_ik`` (a QP: frame task, posture task, configuration and
  velocity limits, solved by daqp) on the MuJoCo model of the scene
  (``mink_controller.py``).
- ``pink``: ``pink.solve_ik`` (the same QP cut on Pinocchio: frame task, posture
  task, configuration and velocity limits, daqp) on the robot's own Pinocchio
  model (``pink_controller.py``).
- ``servo``: MoveIt Servo's singularity handling, reimplemented: undamped
  pseudo-inverse, condition-number deceleration and hard stop, one velocity-cap
  scale, position-limit halt (``servo.py``).

All have the ``Controller`` shape of ``rrc.control.controller`` and return a
``rrc.law.resolved_rate.Solution`` with every field filled, so
``rrc.loop.closed_loop.run_reach`` and ``rrc.loop.metrics.summarize`` treat
them like the resolved-rate controllers. Build them with
``rrc.control.factory.make_controller("mink" | "pink" | "servo", robot, mask, **overrides)``.
"""
