"""Closed-loop simulation: build the loop, run it, hand back a raw run.

``rk4`` (the integrator), ``closed_loop`` (the composed compiled right-hand side and its
recording driver), ``accumulators`` (the per-step metric sums), ``record`` (the record layout
and :class:`~eltrack.sim.record.RawRun`, which :mod:`eltrack.result` reads), and the drivers:
``simulate`` (a single run), ``batch_kernel`` and ``batch`` (many runs in one compiled call),
``stepper`` (one controller step, for a user's real-time loop).
"""
