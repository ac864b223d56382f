// Clock matching (all pairs, or query set vs set): OpenCL twin of kernels/clockmatch.py (same thread
// mapping, same float32 accumulation order, so results agree with Warp's).
// ACC (prepended by the launcher): double where the device has fp64, else float.
#if defined(cl_khr_fp64)
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
#endif

inline float view_dist(float inter, float sa, float sb)
{
    const float m = fmax(sa, sb);
    if (m <= 0.0f) return 0.0f;  // both views empty
    return clamp(1.0f - inter / m, 0.0f, 1.0f);
}

// k-major copy of one view block: column a * s + i of XT is H[a, views[i], :]
__kernel void gather(__global const float* H,     // (N, V, K)
                     __global const int* views,   // (s,)
                     const int s, const int V, const int K, const int cols,
                     __global float* XT,          // (K, cols), zero-initialised
                     __global float* sums)        // (cols,)
{
    const int r = get_global_id(0);
    const int a = r / s;
    const int v = views[r - a * s];
    __global const float* src = H + ((long)a * V + v) * K;
    ACC acc = 0.0f;
    for (int k = 0; k < K; ++k) {
        const float x = src[k];
        XT[(long)k * cols + r] = x;
        acc += (ACC)x;
    }
    sums[r] = (float)acc;
}

// min-sum product of one view block, row set's columns against column set's
// (the same buffers in the one-set case): one work-item per 4 x 4 output tile,
// 16 x 16 work-items per supertile, supertile rows grouped by 8 for cache reuse
__kernel void minsum(__global const float* XTr,    // (K, 4 * C4r) row set's block histograms, k-major
                     __global const float* sums_r, // (4 * C4r,)
                     __global const float* XTc,    // (K, 4 * C4c) column set's
                     __global const float* sums_c, // (4 * C4c,)
                     const int K, const int C4r, const int C4c, const int s,
                     const int n_cols,             // shapes of the column set
                     const int tri,                // 1: one set, pairs a <= b only; 0: every pair
                     const int a0, const int a1,
                     const int rg0, const int n_rg, const int cg0, const int n_cg,
                     const int qoff, const int Q,
                     __global float* out)          // (a1 - a0, n_cols, Q)
{
    const int tid = get_global_id(0);
    const int st = tid / 256;
    const int within = tid - st * 256;
    const int lr = within / 16;
    const int lc = within - lr * 16;
    const int SR = (n_rg + 15) / 16;
    const int SC = (n_cg + 15) / 16;
    const int per_group = 8 * SC;
    const int group = st / per_group;
    const int first = group * 8;
    const int gsize = min(8, SR - first);
    if (gsize <= 0) return;
    const int rem = st - group * per_group;
    const int sr = first + rem % gsize;
    const int sc = rem / gsize;
    const int rgl = sr * 16 + lr;
    const int cgl = sc * 16 + lc;
    if (rgl >= n_rg || cgl >= n_cg) return;
    const int rg = rg0 + rgl;
    const int cg = cg0 + cgl;
    if (tri) {
        const int row_first = max(rg * 4, a0 * s);
        const int col_last = min(cg * 4 + 3, n_cols * s - 1);
        if (col_last / s < row_first / s) return;  // wholly below the diagonal
    }

    float4 acc[4] = {(float4)(0.0f), (float4)(0.0f), (float4)(0.0f), (float4)(0.0f)};
    for (int k = 0; k < K; ++k) {
        const float4 ra = vload4(k * C4r + rg, XTr);
        const float4 cb = vload4(k * C4c + cg, XTc);
        acc[0] += fmin((float4)(ra.x), cb);
        acc[1] += fmin((float4)(ra.y), cb);
        acc[2] += fmin((float4)(ra.z), cb);
        acc[3] += fmin((float4)(ra.w), cb);
    }
    for (int i = 0; i < 4; ++i) {
        const int row = rg * 4 + i;
        if (row < a0 * s || row >= a1 * s) continue;
        const int a = row / s;
        const int vp = row - a * s;
        const float sa = sums_r[row];
        const float accv[4] = {acc[i].x, acc[i].y, acc[i].z, acc[i].w};
        for (int j = 0; j < 4; ++j) {
            const int col = cg * 4 + j;
            if (col >= n_cols * s) continue;
            const int b = col / s;
            if (tri && b < a) continue;
            const int up = col - b * s;
            out[((long)(a - a0) * n_cols + b) * Q + qoff + vp * s + up] = view_dist(accv[j], sa, sums_c[col]);
        }
    }
}

__kernel void reduce_perms(__global const float* dist,  // (a1 - a0, n_cols, Q)
                           __global const int* q_ab,    // (P, V)
                           __global const int* q_ba,    // (P, V)
                           const int P, const int V, const int n_cols, const int Q, const int a0,
                           const int tri,               // 1: one set, D[a, b] and D[b, a]; 0: D[a, b]
                           __global ACC* D)             // (n_rows, n_cols)
{
    const int al = get_global_id(0);
    const int b = get_global_id(1);
    const int a = a0 + al;
    if (tri && b < a) return;
    const int both = tri && b != a;
    __global const float* d = dist + ((long)al * n_cols + b) * Q;
    ACC best_ab = 1.0e30f, best_ba = 1.0e30f;
    for (int p = 0; p < P; ++p) {
        ACC s_ab = 0.0f;
        for (int v = 0; v < V; ++v) s_ab += (ACC)d[q_ab[p * V + v]];
        best_ab = s_ab < best_ab ? s_ab : best_ab;
        if (both) {
            ACC s_ba = 0.0f;
            for (int v = 0; v < V; ++v) s_ba += (ACC)d[q_ba[p * V + v]];
            best_ba = s_ba < best_ba ? s_ba : best_ba;
        }
    }
    D[(long)a * n_cols + b] = best_ab;
    if (both) D[(long)b * n_cols + a] = best_ba;
}
