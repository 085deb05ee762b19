"""File formats: reading and writing meshes and arrays, always atomically."""
