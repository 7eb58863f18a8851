"""Analysis: what a trained controller does, measured the paper's way.

``evaluate`` rolls a controller out at fixed commands, ``metrics`` computes the paper's measures
(pure NumPy), ``report`` turns them into figures and a summary, ``robustness``/``report_robustness``
the perturbation sweeps, ``seeds`` statistics across seeds, ``render`` offscreen video, ``play`` the
controller in MuJoCo's C engine, ``bench`` the throughput benchmark.
"""
