"""The networks: plain ``nn.Module``s with ``forward(batch)`` on a typed batch (:mod:`chord.models.batches`) and typed
outputs; losses are separate functions. They never import the training engine."""
