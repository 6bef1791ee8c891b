"""Shared-control policies: the MI pick-and-place mode machine (seed 000) and ErrP goal inference.

- :mod:`bcijax.policies.pick_place`: user 2-D / robot / user 1-D control modes, eqs. 10-14, Fig. 5.
"""

from bcijax.policies import pick_place

__all__ = ["pick_place"]
