"""Evaluation metrics (the protocol of ../shared/DESIGN.md section 4.5)."""
