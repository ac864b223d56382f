// Surface-area voxeliser: OpenCL twin of kernels/voxel.py::_voxelize_kernel.
// One work-item per triangle; the triangle is cut into s^2 congruent sub-triangles and each
// deposits its area, quantised to int64 units of 1/Q, in the voxel holding its centroid.
// Integer atomics are associative, so the grid does not depend on the work-item order.
// Conventions (grid layout, clamping, error) are documented in kernels/voxel.py.
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
#pragma OPENCL EXTENSION cl_khr_int64_base_atomics : enable
#pragma OPENCL FP_CONTRACT OFF

inline int voxel_of(double3 p, double lo, double inv_h, int res)
{
    const int ix = clamp((int)floor((p.x - lo) * inv_h), 0, res - 1);
    const int iy = clamp((int)floor((p.y - lo) * inv_h), 0, res - 1);
    const int iz = clamp((int)floor((p.z - lo) * inv_h), 0, res - 1);
    return (ix * res + iy) * res + iz;
}

__kernel void voxelize_area(__global const double *V, __global const int *F,
                            const double lo, const double h, const double density,
                            const int max_sub, const int res, const double Q,
                            __global long *grid)
{
    const int t = get_global_id(0);
    const int f0 = F[3 * t], f1 = F[3 * t + 1], f2 = F[3 * t + 2];
    const double3 a = (double3)(V[3 * f0], V[3 * f0 + 1], V[3 * f0 + 2]);
    const double3 b = (double3)(V[3 * f1], V[3 * f1 + 1], V[3 * f1 + 2]);
    const double3 c = (double3)(V[3 * f2], V[3 * f2 + 1], V[3 * f2 + 2]);
    const double3 u = b - a;
    const double3 v = c - a;
    const double area = 0.5 * length(cross(u, v));
    if (!(area > 0.0)) return;
    const double e = fmax(length(u), fmax(length(v), length(c - b)));
    const int s = clamp((int)ceil(density * e / h), 1, max_sub);
    const double fs = (double)s;
    const long q = (long)round(area / (fs * fs) * Q);
    const double inv_h = 1.0 / h;
    const double third = 1.0 / 3.0;
    for (int i = 0; i < s; ++i) {
        for (int j = 0; j < s - i; ++j) {
            const double3 p = a + u * (((double)i + third) / fs) + v * (((double)j + third) / fs);
            atom_add(&grid[voxel_of(p, lo, inv_h, res)], q);
            if (i + j <= s - 2) {
                const double3 p2 = a + u * (((double)i + 2.0 * third) / fs) + v * (((double)j + 2.0 * third) / fs);
                atom_add(&grid[voxel_of(p2, lo, inv_h, res)], q);
            }
        }
    }
}
