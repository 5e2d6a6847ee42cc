"""The simulated true plant and the closed loop.

Plant, friction, disturbances, sensors, single and batched runs, their diagnosis, metrics
and result files.
"""
