// The ARAP local step: OpenCL twin of kernels/arap_local.py (double precision).
//
// Define prepended by the launcher: SQUARINGS (squarings of the shifted Horn
// matrix).  Points are packed double triples (vload3 / vstore3), rotations 9
// doubles a vertex (row-major, as Warp's mat33d), quaternions 4 doubles
// (w, x, y, z).  CSR row pointers and indices are int; each work-item gathers
// over its own row (deterministic, no atomics).

#pragma OPENCL EXTENSION cl_khr_fp64 : enable

__kernel void rotations(__global const double *X, __global const double *V, __global const int *rowptr,
                        __global const int *col, __global const double *w, __global double *q,
                        __global double *R, const int n)
{
    // S_i = sum_j w_ij (x_i - x_j)(v_i - v_j)^T; R_i by Horn's method, warm-started from q_i (updated in place)
    const int i = get_global_id(0);
    if (i >= n) return;
    const double3 xi = vload3(i, X), vi = vload3(i, V);
    double S[9] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    for (int k = rowptr[i]; k < rowptr[i + 1]; ++k) {
        const int j = col[k];
        const double3 dx = w[k] * (xi - vload3(j, X)), dv = vi - vload3(j, V);
        S[0] += dx.x * dv.x; S[1] += dx.x * dv.y; S[2] += dx.x * dv.z;
        S[3] += dx.y * dv.x; S[4] += dx.y * dv.y; S[5] += dx.y * dv.z;
        S[6] += dx.z * dv.x; S[7] += dx.z * dv.y; S[8] += dx.z * dv.z;
    }
    // Horn's sums are rest times current: M = S^T, so xy = M[0][1] = S[1][0] and so on
    const double xx = S[0], yx = S[1], zx = S[2], xy = S[3], yy = S[4], zy = S[5], xz = S[6], yz = S[7], zz = S[8];
    double sq = 0.0;
    for (int a = 0; a < 9; ++a) sq += S[a] * S[a];
    const double sigma = 2.0 * sqrt(sq);
    double B[16] = {xx + yy + zz + sigma, yz - zy, zx - xz, xy - yx,
                    yz - zy, xx - yy - zz + sigma, xy + yx, zx + xz,
                    zx - xz, xy + yx, -xx + yy - zz + sigma, yz + zy,
                    xy - yx, zx + xz, yz + zy, -xx - yy + zz + sigma};
    double T[16];
    for (int s = 0; s < SQUARINGS; ++s) {
        double m = 0.0;
        for (int r = 0; r < 4; ++r)
            for (int c = 0; c < 4; ++c) {
                double acc = 0.0;
                for (int t = 0; t < 4; ++t) acc += B[4 * r + t] * B[4 * t + c];
                T[4 * r + c] = acc;
                m = fmax(m, fabs(acc));
            }
        const double inv = 1.0 / fmax(m, 1.0e-300);
        for (int a = 0; a < 16; ++a) B[a] = T[a] * inv;
    }
    const double g[4] = {q[4 * i] + 5.0e-4, q[4 * i + 1] + 3.0e-4, q[4 * i + 2] + 2.0e-4, q[4 * i + 3] + 1.0e-4};
    double p[4];
    for (int r = 0; r < 4; ++r) p[r] = B[4 * r] * g[0] + B[4 * r + 1] * g[1] + B[4 * r + 2] * g[2] + B[4 * r + 3] * g[3];
    const double nq = sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2] + p[3] * p[3]);
    if (nq > 0.0) {
        for (int r = 0; r < 4; ++r) p[r] /= nq;
    } else {
        p[0] = 1.0; p[1] = 0.0; p[2] = 0.0; p[3] = 0.0;
    }
    for (int r = 0; r < 4; ++r) q[4 * i + r] = p[r];
    const double qw = p[0], qx = p[1], qy = p[2], qz = p[3];
    __global double *Ri = R + 9 * i;
    Ri[0] = qw * qw + qx * qx - qy * qy - qz * qz; Ri[1] = 2.0 * (qx * qy - qw * qz); Ri[2] = 2.0 * (qx * qz + qw * qy);
    Ri[3] = 2.0 * (qx * qy + qw * qz); Ri[4] = qw * qw - qx * qx + qy * qy - qz * qz; Ri[5] = 2.0 * (qy * qz - qw * qx);
    Ri[6] = 2.0 * (qx * qz - qw * qy); Ri[7] = 2.0 * (qy * qz + qw * qx); Ri[8] = qw * qw - qx * qx - qy * qy + qz * qz;
}

__kernel void rhs(__global const double *V, __global const int *rowptr, __global const int *col,
                  __global const double *w, __global const double *R, __global double *b, const int n)
{
    // b_i = sum_j w_ij (R_i + R_j)(v_i - v_j) / 2
    const int i = get_global_id(0);
    if (i >= n) return;
    const double3 vi = vload3(i, V);
    __global const double *Ri = R + 9 * i;
    double3 acc = (double3)(0.0);
    for (int k = rowptr[i]; k < rowptr[i + 1]; ++k) {
        const int j = col[k];
        __global const double *Rj = R + 9 * j;
        const double3 d = vi - vload3(j, V);
        const double h = 0.5 * w[k];
        acc.x += h * ((Ri[0] + Rj[0]) * d.x + (Ri[1] + Rj[1]) * d.y + (Ri[2] + Rj[2]) * d.z);
        acc.y += h * ((Ri[3] + Rj[3]) * d.x + (Ri[4] + Rj[4]) * d.y + (Ri[5] + Rj[5]) * d.z);
        acc.z += h * ((Ri[6] + Rj[6]) * d.x + (Ri[7] + Rj[7]) * d.y + (Ri[8] + Rj[8]) * d.z);
    }
    vstore3(acc, i, b);
}
