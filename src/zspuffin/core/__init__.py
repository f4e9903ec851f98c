"""Leaf numerics: vector algebra on rows (the batch-last layout), small linear solves and the
integrators. Nothing here imports anything of zspuffin's above it."""
