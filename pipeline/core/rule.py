"""The similarity rule of JoinCGS, as every stage reads it from the config.

Two grasps are the same gripper when, under one labelling, every contact distance of the
other is within ``+-matches.distance_tolerance`` of the reference's and every clamp axis
lies inside the friction cone of half-angle ``atan(matches.friction)`` about the
reference's (ALGORITHM.md, step 6). The join finds such pairs through *side bins*: the
log of a side length in bins of width ``u = ln((1 + tol) / (1 - tol)) / matches.bins_per_range``,
so a side's match range ``[s (1 - tol), s (1 + tol)]`` spans ``bins_per_range`` bins.

The SQL steps use the same formulas as macros (``sql/match/00_macros.sql``: ``bin_of``,
``bin_from``, ``bin_to``); ``tests/test_rule.py`` checks that the two agree.
"""
import math

import numpy as np

BIN_SLACK = 1e-9   # a match range's first and last bin are widened by this much of a bin,
                   # so that rounding can only add a bin, never lose one


def tolerance(cfg):
    """``matches.distance_tolerance``: the relative error a contact distance may have."""
    return float(cfg["matches"]["distance_tolerance"])


def cone_deg(cfg):
    """The friction cone's half-angle ``atan(matches.friction)`` in degrees."""
    return math.degrees(math.atan(float(cfg["matches"]["friction"])))


def cos_cone(cfg):
    """The cosine of the friction cone's half-angle: an axis is inside when ``|cos| >=`` it."""
    return math.cos(math.atan(float(cfg["matches"]["friction"])))


def view_ratio(tol):
    """``(1 + tol) / (1 - tol)``: two lengths each within ``+-tol`` of a third are within
    this ratio of each other (the labellings a grasp may match under, :mod:`pipeline.search.features`)."""
    return (1.0 + tol) / (1.0 - tol)


def bin_width(cfg):
    """``u``: the log-width of a side bin, a match range split in ``matches.bins_per_range``."""
    return math.log(view_ratio(tolerance(cfg))) / cfg["matches"]["bins_per_range"]


def side_bin(side, u):
    """The bin ``floor(ln(side) / u)`` of each length (SQL ``bin_of``).

    Returns
    -------
    int32 array of the shape of ``side``
    """
    return np.floor(np.log(side) / u).astype(np.int32)


def bin_range(side, tol, u):
    """The first and last bin the match range ``[side (1 - tol), side (1 + tol)]`` of each
    length reaches, widened by :data:`BIN_SLACK` (SQL ``bin_from``, ``bin_to``).

    Returns
    -------
    first, last : int64 arrays of the shape of ``side``
    """
    first = np.floor(np.log(side * (1 - tol)) / u - BIN_SLACK).astype(np.int64)
    last = np.floor(np.log(side * (1 + tol)) / u + BIN_SLACK).astype(np.int64)
    return first, last
