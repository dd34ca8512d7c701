"""Importers: real networks (TNTP, MAC-POSTS, OSM, SUMO) to scenario directories."""
