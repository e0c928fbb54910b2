"""Ingest shared by the bag replay and the live node: decode -> rig sync -> triplets -> samples."""
