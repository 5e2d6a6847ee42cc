"""Reference trajectories.

The Duffing signals, joint-space and Cartesian references, and the paper's RR reference.
"""
