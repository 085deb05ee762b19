"""Evaluation metrics (the protocol of docs/conventions.md, "Evaluation protocol")."""
