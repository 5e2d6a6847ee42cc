"""The controllers, the high-gain estimator and the linear analysis of the sampled loop."""
