"""The networks: plain ``nn.Module``s with ``forward(batch)`` and typed outputs; losses are
separate functions. They never import the training engine (``chord.train``)."""
