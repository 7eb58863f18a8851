"""The gait layer: a spec's CPG, transitions, costs and observations compiled into Warp kernels."""
