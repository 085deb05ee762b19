"""Objects: the six procedural category families, canonical frames, mesh import, SDF samples.

>>> from chord.objects import sample_instance
>>> inst = sample_instance("mug", seed=0)   # watertight trimesh in the mug's canonical frame
"""

from chord.objects.categories import CATEGORIES, Category, ObjectInstance, category_names, get_category, sample_instance
from chord.objects.symmetry import Symmetry

__all__ = ["CATEGORIES", "Category", "ObjectInstance", "Symmetry", "category_names", "get_category", "sample_instance"]
