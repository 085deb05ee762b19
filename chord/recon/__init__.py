"""From signed distances to meshes: grid evaluation and marching cubes."""
