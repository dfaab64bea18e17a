"""The construction robot's motion: the planner, its collision world, joint-space motion, the base search, grasps and the site per op."""
