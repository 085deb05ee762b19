"""Rendering: exact ray-cast depth / normal / mask maps (``maps``) and lit RGB images (``rgb``)."""
