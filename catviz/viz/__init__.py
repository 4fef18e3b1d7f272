"""Everything Rerun: entity paths, colours, the blueprint, and logging of frames."""
