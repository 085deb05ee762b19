"""Grasps: synthesis, templates and quality figures."""
