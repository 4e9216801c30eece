"""Pure numerics (no file I/O): rotations, constraint models, fitting, force criteria,
selection, segmentation, simulation."""
