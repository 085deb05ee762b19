"""chord: category-level reconstruction of hand-held objects from one RGB image (CHORD, ICCV 2023)."""

__version__ = "0.1.0"
