"""Analyses built on the simulations: reproduction of the paper, stability, validation."""
