"""Replaying an op in PyBullet (paper §5): the scene, the renders, the drive, and the render against the grid estimate."""
