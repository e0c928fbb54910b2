"""Synthetic multi-camera driving world: rigs, trajectories, textured scene, renderer, bag writer."""
