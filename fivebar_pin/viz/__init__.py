"""Visualisation: Meshcat scenes, animations and self-contained HTML players."""
