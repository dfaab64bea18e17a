"""The visibility model (Eq. 4-7) and its casters: voxel ray casting, exact mesh casting and the compiled fan kernels."""
