"""Pure numerics: rotations, constraint models, fitting, criteria, selection, segmentation, simulation. No file I/O."""
