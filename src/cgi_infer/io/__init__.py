"""Input/output: readers, synchronisation, frame transforms, configs, reports."""
