"""The image -> mesh pipeline: the maps G_N and G_S take, the models in order, surface extraction."""
