"""Geometry every layer above shares: transforms and the camera view test, points on meshes, occupancy grids."""
