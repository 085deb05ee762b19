"""Experiment tables and evaluations of trained networks."""
