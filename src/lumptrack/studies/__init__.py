"""Studies built on the toolkit.

The paper's reproduction, arm scenarios, sweeps, the λ bisection and the paper's figures.
"""
