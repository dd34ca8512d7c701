"""Demand estimation from link counts (DODE) on the CTM; counts from SUMO detectors."""
