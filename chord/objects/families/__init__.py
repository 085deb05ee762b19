"""Procedural generators, one module per category; each exposes
``build(rng) -> (mesh, params, anchors)`` (see :mod:`chord.objects.categories`)."""
