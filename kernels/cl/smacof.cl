// SMACOF Guttman transform: OpenCL twin of kernels/smacof/ (passes.py, nonmetric_kernels.py).
//
// Defines prepended by the launcher: ROWS (rows a work-group owns, 4) and
// ACC_FP64 (1 when the device has cl_khr_fp64: the stress history and the
// PAVA block sums are kept in double; else in float).  X is stored as n x 3 floats (no float3 padding).
//
// guttman_rows: work-group g owns rows g*ROWS .. g*ROWS+ROWS-1; work-item t
// visits columns t, t + local_size, ... (consecutive work-items read
// consecutive columns: coalesced), each x_j serving ROWS rows.  Every
// work-item keeps Kahan-compensated float partial sums, the work-group
// combines them by a tree reduction in local memory.

#if ACC_FP64
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
typedef double acc_t;
#else
typedef float acc_t;
#endif

#define NACC (5 * ROWS)
#define MAX_WG 256
#include "reduce.h"

__kernel void guttman_rows(
    __global const float *D, __global const float *W, const int weighted, const int n,
    __global const float *X_in, const float scale, __global const int *state,
    __global float *X_out, __global float *rowstat)
{
    __local float red[NACC * MAX_WG];
    if (state[0] >= 0) return;  // converged: the whole work-group leaves together
    const int lane = get_local_id(0);
    const int wg = get_local_size(0);
    const int i0 = get_group_id(0) * ROWS;
    float xi[ROWS][3];
    int ri[ROWS];
    for (int r = 0; r < ROWS; ++r) {
        ri[r] = min(i0 + r, n - 1);  // rows past n are computed and discarded
        for (int c = 0; c < 3; ++c) xi[r][c] = X_in[3 * ri[r] + c];
    }
    float s[NACC], comp[NACC];
    for (int a = 0; a < NACC; ++a) { s[a] = 0.0f; comp[a] = 0.0f; }
    for (int j = lane; j < n; j += wg) {
        const float xj0 = X_in[3 * j], xj1 = X_in[3 * j + 1], xj2 = X_in[3 * j + 2];
        for (int r = 0; r < ROWS; ++r) {
            const size_t at = (size_t)ri[r] * (size_t)n + (size_t)j;
            const float delta = D[at];
            const float w = weighted ? W[at] : 1.0f;
            const float d0 = xi[r][0] - xj0, d1 = xi[r][1] - xj1, d2 = xi[r][2] - xj2;
            const float d = sqrt(d0 * d0 + d1 * d1 + d2 * d2);
            const float ratio = d > 0.0f ? w * delta / d : 0.0f;
            const float e = delta - d;
            float v[5] = {ratio * d0, ratio * d1, ratio * d2, w * e * e, w * d * d};
            for (int c = 0; c < 5; ++c) kahan_add(&s[5 * r + c], &comp[5 * r + c], v[c]);
        }
    }
    tree_reduce(red, s, comp, NACC, lane, wg);
    if (lane == 0) {
        for (int r = 0; r < ROWS; ++r) {
            const int i = i0 + r;
            if (i >= n) break;
            for (int c = 0; c < 3; ++c) X_out[3 * i + c] = scale * red[(5 * r + c) * MAX_WG];
            rowstat[2 * i] = red[(5 * r + 3) * MAX_WG];
            rowstat[2 * i + 1] = red[(5 * r + 4) * MAX_WG];
        }
    }
}

// X_out = A Y for a dense n x n A (the V+ product of weighted SMACOF)
__kernel void matvec3_rows(
    __global const float *A, __global const float *Y, const int n, __global const int *state,
    __global float *X_out)
{
    __local float red[3 * ROWS * MAX_WG];
    if (state[0] >= 0) return;
    const int lane = get_local_id(0);
    const int wg = get_local_size(0);
    const int i0 = get_group_id(0) * ROWS;
    int ri[ROWS];
    for (int r = 0; r < ROWS; ++r) ri[r] = min(i0 + r, n - 1);
    float s[3 * ROWS], comp[3 * ROWS];
    for (int a = 0; a < 3 * ROWS; ++a) { s[a] = 0.0f; comp[a] = 0.0f; }
    for (int j = lane; j < n; j += wg) {
        const float y[3] = {Y[3 * j], Y[3 * j + 1], Y[3 * j + 2]};
        for (int r = 0; r < ROWS; ++r) {
            const float aij = A[(size_t)ri[r] * (size_t)n + (size_t)j];
            for (int c = 0; c < 3; ++c) kahan_add(&s[3 * r + c], &comp[3 * r + c], aij * y[c]);
        }
    }
    tree_reduce(red, s, comp, 3 * ROWS, lane, wg);
    if (lane == 0) {
        for (int r = 0; r < ROWS; ++r) {
            const int i = i0 + r;
            if (i >= n) break;
            for (int c = 0; c < 3; ++c) X_out[3 * i + c] = red[(3 * r + c) * MAX_WG];
        }
    }
}

// raw stress (metric MDS) or Stress-1 = sqrt(stress / sum d^2) (non-metric MDS) of iterate k
static acc_t criterion(__global const acc_t *history, const int k, const int stress1)
{
    const acc_t s = history[2 * k];
    if (!stress1) return s;
    const acc_t q = history[2 * k + 1];
    return q > (acc_t)0 ? sqrt(s / q) : (acc_t)0;
}

// Pickup's rule on iterate it: stop when crit(it-1) / crit(it) - 1 < rtol, crit(it) = 0 or it = max_iter
static void stopping_rule(__global const acc_t *history, const int it, const int max_iter, const acc_t rtol,
                          const int stress1, __global int *state)
{
    int done = it >= max_iter;
    if (it >= 1) {
        const acc_t prev = criterion(history, it - 1, stress1);
        const acc_t cur = criterion(history, it, stress1);
        if (cur <= (acc_t)0) done = 1;
        else if (prev / cur - (acc_t)1 < rtol) done = 1;
    }
    if (done) state[0] = it;
}

// one work-group: history[it] = (raw stress, sum_{i<j} w d^2), then Pickup's stopping rule
__kernel void reduce_stress(
    __global const float *rowstat, const int n, const int it, const int max_iter, const acc_t rtol,
    const int stress1, __global acc_t *history, __global int *state)
{
    __local acc_t red[2 * MAX_WG];
    if (state[0] >= 0) return;
    const int lane = get_local_id(0);
    const int wg = get_local_size(0);
    acc_t a0 = 0, a1 = 0;
    for (int i = lane; i < n; i += wg) {
        a0 += (acc_t)rowstat[2 * i];
        a1 += (acc_t)rowstat[2 * i + 1];
    }
    red[lane] = a0;
    red[MAX_WG + lane] = a1;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int step = wg / 2; step > 0; step >>= 1) {
        if (lane < step) {
            red[lane] += red[lane + step];
            red[MAX_WG + lane] += red[MAX_WG + lane + step];
        }
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    if (lane == 0) {
        // rows count every pair twice
        history[2 * it] = (acc_t)0.5 * red[0];
        history[2 * it + 1] = (acc_t)0.5 * red[MAX_WG];
        stopping_rule(history, it, max_iter, rtol, stress1, state);
    }
}

// ---------------------------------------------------------------------------- non-metric kernels
//
// Sorted pairs as in kernels/smacof/nonmetric_kernels.py: ij[p] = i << 16 | j (i < j < 65536)
// sorted by dissimilarity; tie group g holds pairs starts[g] .. starts[g + 1] - 1
// (grouped = 0: one pair a group, starts unread); groups below g_first are
// the zero (missing) dissimilarities and keep disparity 0.  Group-walking
// kernels stride by n_threads (1 on a CPU device, one a group on a GPU).

static void group_range(__global const int *starts, const int grouped, const int g, int *lo, int *hi)
{
    if (grouped) { *lo = starts[g]; *hi = starts[g + 1]; }
    else { *lo = g; *hi = g + 1; }
}

static float group_dsum(__global const uint *ij, const int lo, const int hi, __global const float *X)
{
    float s = 0.0f;
    for (int p = lo; p < hi; ++p) {
        const int i = (int)(ij[p] >> 16), j = (int)(ij[p] & 0xFFFFu);
        const float d0 = X[3 * i] - X[3 * j], d1 = X[3 * i + 1] - X[3 * j + 1], d2 = X[3 * i + 2] - X[3 * j + 2];
        s += sqrt(d0 * d0 + d1 * d1 + d2 * d2);
    }
    return s;
}

// gsum[g] = sum of d_ij(X) over the pairs of group g
__kernel void group_distances(
    __global const uint *ij, __global const int *starts, const int grouped, const int g_first, const int G,
    const int n_threads, __global const float *X, __global const int *state, __global float *gsum)
{
    if (state[0] >= 0) return;
    for (int g = get_global_id(0); g < G; g += n_threads) {
        if (g < g_first) continue;
        int lo, hi;
        group_range(starts, grouped, g, &lo, &hi);
        gsum[g] = group_dsum(ij, lo, hi, X);
    }
}

// gsum[g] = sum w_p y_p, gw[g] = sum w_p over group g (the standalone isotonic regression)
__kernel void group_sums(
    __global const float *y, __global const float *w, const int weighted, __global const int *starts,
    const int grouped, __global float *gsum, __global float *gw)
{
    const int g = get_global_id(0);
    int lo, hi;
    group_range(starts, grouped, g, &lo, &hi);
    float s = 0.0f, sw = 0.0f;
    for (int p = lo; p < hi; ++p) {
        const float wv = weighted ? w[p] : 1.0f;
        s += wv * y[p];
        sw += wv;
    }
    gsum[g] = s;
    gw[g] = sw;
}

// group g as a PAVA point: (weighted sum, weight)
static void group_point(__global const float *gsum, __global const float *gw, const int weighted,
                        __global const int *starts, const int grouped, const int g, acc_t *s, acc_t *ws)
{
    int lo, hi;
    group_range(starts, grouped, g, &lo, &hi);
    *s = (acc_t)gsum[g];
    *ws = weighted ? (acc_t)gw[g] : (acc_t)(hi - lo);
}

// Pool-adjacent-violators on groups g_first .. G-1: a single work-item (launch (1,), (1,)).
// Finished blocks on a stack (blk[3t .. 3t+2]: weighted sum, weight, one past the last group), the
// block being built in registers; then the scale making the sum over pairs of dhat^2 = target_ss
// (0: none).  mode 1 writes gfit here (CPU devices); mode 0 leaves it to pava_expand (GPUs).
__kernel void pava(
    __global const float *gsum, __global const float *gw, const int weighted, __global const int *starts,
    const int grouped, const int g_first, const int G, const acc_t target_ss, const int mode,
    __global const int *state, __global acc_t *blk, __global acc_t *info, __global float *gfit)
{
    if (state[0] >= 0) return;
    int top = -1;
    acc_t cs = 0, cw = 0;
    if (G > g_first) group_point(gsum, gw, weighted, starts, grouped, g_first, &cs, &cw);
    for (int g = g_first + 1; g < G; ++g) {
        acc_t s, ws;
        group_point(gsum, gw, weighted, starts, grouped, g, &s, &ws);
        // branch-light PAVA (see kernels/smacof/nonmetric_kernels.py): the current block always goes to the slot above
        // the stack and is kept only when the new point lies above its mean, else the point is pooled
        const int push = cs * ws < s * cw;
        blk[3 * top + 3] = cs; blk[3 * top + 4] = cw; blk[3 * top + 5] = (acc_t)g;
        top = push ? top + 1 : top;
        cs = push ? s : cs + s;
        cw = push ? ws : cw + ws;
        // pool back while the previous block is not below (exits at once after a push)
        while (top >= 0 && !(blk[3 * top] * cw < cs * blk[3 * top + 1])) {
            cs += blk[3 * top]; cw += blk[3 * top + 1]; --top;
        }
    }
    if (G > g_first) { ++top; blk[3 * top] = cs; blk[3 * top + 1] = cw; blk[3 * top + 2] = (acc_t)G; }
    acc_t ss = 0;
    int prev = g_first;
    for (int b = 0; b <= top; ++b) {
        const acc_t v = blk[3 * b] / blk[3 * b + 1];
        const int e = (int)blk[3 * b + 2];
        int lo0, hi0, lo1, hi1;
        group_range(starts, grouped, prev, &lo0, &hi0);
        group_range(starts, grouped, e - 1, &lo1, &hi1);
        ss += (acc_t)(hi1 - lo0) * v * v;
        prev = e;
    }
    const acc_t scale = (target_ss > (acc_t)0 && ss > (acc_t)0) ? sqrt(target_ss / ss) : (acc_t)1;
    info[0] = (acc_t)(top + 1);
    info[1] = scale;
    if (mode == 1) {
        int q = g_first;
        for (int b = 0; b <= top; ++b) {
            const float v = (float)(scale * blk[3 * b] / blk[3 * b + 1]);
            const int e = (int)blk[3 * b + 2];
            for (; q < e; ++q) gfit[q] = v;
        }
    }
}

// gfit[g] = scaled mean of the block holding g (one work-item a group, binary search on block ends)
__kernel void pava_expand(
    __global const acc_t *blk, __global const acc_t *info, const int g_first, const int G,
    __global const int *state, __global float *gfit)
{
    const int g = get_global_id(0);
    if (state[0] >= 0 || g < g_first || g >= G) return;
    int lo = 0, hi = (int)info[0] - 1;
    while (lo < hi) {
        const int mid = (lo + hi) / 2;
        if ((int)blk[3 * mid + 2] <= g) lo = mid + 1;
        else hi = mid;
    }
    gfit[g] = (float)(info[1] * blk[3 * lo] / blk[3 * lo + 1]);
}

// out[p] = gfit[group of p]
__kernel void ungroup(__global const int *starts, const int grouped, __global const float *gfit, __global float *out)
{
    const int g = get_global_id(0);
    int lo, hi;
    group_range(starts, grouped, g, &lo, &hi);
    const float v = gfit[g];
    for (int p = lo; p < hi; ++p) out[p] = v;
}

// M[i, j] = M[j, i] = gfit[group of (i, j)] (the n x n disparity matrix the Guttman kernel streams)
__kernel void scatter_groups(
    __global const uint *ij, __global const int *starts, const int grouped, const int G, const int n,
    const int n_threads, __global const float *gfit, __global const int *state, __global float *M)
{
    if (state[0] >= 0) return;
    for (int g = get_global_id(0); g < G; g += n_threads) {
        int lo, hi;
        group_range(starts, grouped, g, &lo, &hi);
        const float v = gfit[g];
        for (int p = lo; p < hi; ++p) {
            const size_t i = ij[p] >> 16, j = ij[p] & 0xFFFFu;
            M[i * (size_t)n + j] = v;
            M[j * (size_t)n + i] = v;
        }
    }
}
