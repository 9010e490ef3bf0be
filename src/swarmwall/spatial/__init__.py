"""Spatial indexing below the world and the metrics: cell lists for O(N) neighbour searches, Verlet
candidate lists for sensing."""
