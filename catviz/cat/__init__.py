"""The trainable CAT network: SPADE decoder, prototypes, checkpoints, per-frame runner."""
