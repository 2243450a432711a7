"""File formats: images, depth maps, models, datasets (and meshes)."""
