// Variance-unfolding projected gradients: OpenCL twin of kernels/unfold.py.
//
// Define prepended by the launcher: MAX_WG (work-items of the centroid
// reduction, a power of two).  Positions are packed float triples (vload3 /
// vstore3: 12 bytes a vertex, as Warp's vec3).  CSR row pointers and indices
// are int; every kernel gathers over its own row (deterministic, no atomics).

__kernel void centroid(__global const float *X, __global float *c, const int n)
{
    // one work-group: fixed strided partial sums, then a local tree (deterministic)
    __local float red[3 * MAX_WG];
    const int lane = get_local_id(0);
    const int wg = get_local_size(0);
    float3 s = (float3)(0.0f);
    for (int j = lane; j < n; j += wg) s += vload3(j, X);
    red[lane] = s.x; red[MAX_WG + lane] = s.y; red[2 * MAX_WG + lane] = s.z;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int step = wg / 2; step > 0; step >>= 1) {
        if (lane < step)
            for (int a = 0; a < 3; ++a) red[a * MAX_WG + lane] += red[a * MAX_WG + lane + step];
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    if (lane == 0) {
        const float inv = 1.0f / (float)n;
        c[0] = red[0] * inv; c[1] = red[MAX_WG] * inv; c[2] = red[2 * MAX_WG] * inv;
    }
}

__kernel void ascent(__global const float *X, __global const float *c, __global const int *rowptr,
                     __global const int *col, __global const float *val, __global const float *B,
                     const float a, const float eta, __global float *Y, const int n)
{
    // Y = X + eta * (a (X - c) - A X + B)
    const int i = get_global_id(0);
    if (i >= n) return;
    const float3 xi = vload3(i, X);
    const float3 cc = (float3)(c[0], c[1], c[2]);
    float3 g = a * (xi - cc) + vload3(i, B);
    for (int k = rowptr[i]; k < rowptr[i + 1]; ++k) g -= val[k] * vload3(col[k], X);
    vstore3(xi + eta * g, i, Y);
}

inline float excess(const float L, const float lo, const float hi) { return L - clamp(L, lo, hi); }

inline float3 jacobi_point(__global const float *X, __global const int *rowptr, __global const int *nbr,
                           __global const float *lo, __global const float *hi, __global const float *w,
                           const float omega, const int i)
{
    // vertex i after one Jacobi sweep with averaging: X_i + omega * mean_k delta_k
    float3 xi = vload3(i, X);
    float3 acc = (float3)(0.0f);
    const int k0 = rowptr[i], k1 = rowptr[i + 1];
    for (int k = k0; k < k1; ++k) {
        const float3 d = vload3(nbr[k], X) - xi;
        const float L = sqrt(dot(d, d));
        if (L > 1.0e-20f) acc += (0.5f * w[k] * excess(L, lo[k], hi[k]) / L) * d;
    }
    if (k1 > k0) xi += (omega / (float)(k1 - k0)) * acc;
    return xi;
}

__kernel void project(__global const float *X, __global const int *rowptr, __global const int *nbr,
                      __global const float *lo, __global const float *hi, __global const float *w,
                      const float omega, __global float *Y, const int n)
{
    // one Jacobi sweep with averaging: Y_i = X_i + omega * mean_k delta_k
    const int i = get_global_id(0);
    if (i >= n) return;
    vstore3(jacobi_point(X, rowptr, nbr, lo, hi, w, omega, i), i, Y);
}

__kernel void project_cheb(__global const float *X, __global const float *P, __global const int *rowptr,
                           __global const int *nbr, __global const float *lo, __global const float *hi,
                           __global const float *w, const float omega, const float wc, __global float *Y,
                           const int n)
{
    // one Jacobi sweep xhat of X, then Y_i = wc (xhat_i - P_i) + P_i (P: the positions before X)
    const int i = get_global_id(0);
    if (i >= n) return;
    const float3 xi = jacobi_point(X, rowptr, nbr, lo, hi, w, omega, i);
    const float3 p = vload3(i, P);
    vstore3(p + wc * (xi - p), i, Y);
}

__kernel void violation(__global const float *X, __global const int *rowptr, __global const int *nbr,
                        __global const float *lo, __global const float *hi, __global float *out, const int n)
{
    // out_i = max_k |excess_k| / lo_k over the constraints of vertex i
    const int i = get_global_id(0);
    if (i >= n) return;
    const float3 xi = vload3(i, X);
    float m = 0.0f;
    for (int k = rowptr[i]; k < rowptr[i + 1]; ++k) {
        const float3 d = vload3(nbr[k], X) - xi;
        m = fmax(m, fabs(excess(sqrt(dot(d, d)), lo[k], hi[k])) / lo[k]);
    }
    out[i] = m;
}
