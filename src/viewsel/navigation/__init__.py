"""Where the supervising robots can go: the 2D grid and paths of ground robots, the 3D grid of drones, the fleet and its start."""
