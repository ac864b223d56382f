// 3D SURF box-filter Hessian saliency: OpenCL twin of kernels/surf3d.py::_hessian_kernel.
// One work-item per (lattice point, filter size); filter layout, normalisation and the
// determinant weights are documented in kernels/surf3d.py.
#pragma OPENCL EXTENSION cl_khr_fp64 : enable

// kernels/surf3d.py::SUPPORT_TOL
#define SUPPORT_TOL 1e-9

inline double corner(__global const double *I, int n1, int x, int y, int z)
{
    x = clamp(x, 0, n1 - 1);
    y = clamp(y, 0, n1 - 1);
    z = clamp(z, 0, n1 - 1);
    return I[((long)x * n1 + y) * n1 + z];
}

// sum over voxels [lo, hi) (half-open; clamped corners clip the box to the grid)
inline double box(__global const double *I, int n1, int3 lo, int3 hi)
{
    return corner(I, n1, hi.x, hi.y, hi.z) - corner(I, n1, lo.x, hi.y, hi.z)
         - corner(I, n1, hi.x, lo.y, hi.z) - corner(I, n1, hi.x, hi.y, lo.z)
         + corner(I, n1, lo.x, lo.y, hi.z) + corner(I, n1, lo.x, hi.y, lo.z)
         + corner(I, n1, hi.x, lo.y, lo.z) - corner(I, n1, lo.x, lo.y, lo.z);
}

inline int get_c(int3 v, int a) { return a == 0 ? v.x : (a == 1 ? v.y : v.z); }

inline int3 set_c(int3 v, int a, int x)
{
    if (a == 0) v.x = x; else if (a == 1) v.y = x; else v.z = x;
    return v;
}

inline double d2(__global const double *I, int n1, int3 c, int L, int a)
{
    const int lobe = L / 3, r = (L - 1) / 2, m = (lobe - 1) / 2, w = lobe - 1;
    int3 lo = c - w, hi = c + w + 1;
    lo = set_c(lo, a, get_c(c, a) - r);
    hi = set_c(hi, a, get_c(c, a) + r + 1);
    const double whole = box(I, n1, lo, hi);
    lo = set_c(lo, a, get_c(c, a) - m);
    hi = set_c(hi, a, get_c(c, a) + m + 1);
    return whole - 3.0 * box(I, n1, lo, hi);
}

inline double dmix(__global const double *I, int n1, int3 c, int L, int a, int b)
{
    const int lobe = L / 3, w = lobe - 1;
    const int ca = get_c(c, a), cb = get_c(c, b);
    int3 lo = c - w, hi = c + w + 1;
    lo = set_c(lo, a, ca + 1); hi = set_c(hi, a, ca + lobe + 1);
    lo = set_c(lo, b, cb + 1); hi = set_c(hi, b, cb + lobe + 1);
    const double pp = box(I, n1, lo, hi);
    lo = set_c(lo, b, cb - lobe); hi = set_c(hi, b, cb);
    const double pm = box(I, n1, lo, hi);
    lo = set_c(lo, a, ca - lobe); hi = set_c(hi, a, ca);
    const double mm = box(I, n1, lo, hi);
    lo = set_c(lo, b, cb + 1); hi = set_c(hi, b, cb + lobe + 1);
    const double mp = box(I, n1, lo, hi);
    return pp + mm - pm - mp;
}

__kernel void hessian_responses(__global const double *I, const int n1, const int n, const int step,
                                __global const int *sizes, const double w2, const double w3,
                                __global float *R)
{
    const int p = get_global_id(0);
    const int s = get_global_id(1);
    const int i = p / (n * n), j = (p / n) % n, k = p % n;
    const int hstep = step / 2;
    const int3 c = (int3)(i * step + hstep, j * step + hstep, k * step + hstep);
    const int L = sizes[s];
    // every box of this filter lies in the cube of side L about c: no area there, no response
    const int r = (L - 1) / 2;
    if (box(I, n1, c - r, c + r + 1) <= SUPPORT_TOL) {
        R[((long)s * n * n + i * n + j) * n + k] = 0.0f;
        return;
    }
    const double norm = 1.0 / ((double)L * (double)L * (double)L);
    const double dxx = d2(I, n1, c, L, 0) * norm;
    const double dyy = d2(I, n1, c, L, 1) * norm;
    const double dzz = d2(I, n1, c, L, 2) * norm;
    const double dxy = dmix(I, n1, c, L, 0, 1) * norm;
    const double dxz = dmix(I, n1, c, L, 0, 2) * norm;
    const double dyz = dmix(I, n1, c, L, 1, 2) * norm;
    const double det = dxx * dyy * dzz + 2.0 * w3 * dxy * dxz * dyz
                     - w2 * (dxx * dyz * dyz + dyy * dxz * dxz + dzz * dxy * dxy);
    R[((long)s * n * n + i * n + j) * n + k] = (float)fabs(det);
}
