"""Tuning of a document's parameters against pseudo-online objectives (issue 13, section 3).

:mod:`bcijax.tuning.gradient`: gradient-based tuning of the filter cascade with optax, through a
sigmoid relaxation of the command decisions (eqs. 4, 7-9) whose temperature anneals.
"""
