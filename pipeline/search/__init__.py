"""Stages 3-4: quality (the VBQM window, counted exactly by numba kernels: triples for
n = 3 clamps, subsets for n >= 4) and candidates (every grasp in the window with its
frame-invariant feature vector and views); the cell kernels the descent uses."""
