// Dense block mat-vec Y = A X and elementwise squaring: OpenCL twin of kernels/dense.py.
//
// Defines prepended by the launcher: ROWS (rows a work-group owns, 2), WIDTH
// (columns of the padded X: 4, 8 or 16) and MAX_WG (largest work-group, 256).
// A is r x n, X is n x WIDTH and Y is r x WIDTH, all row-major float.
//
// block_matvec_rows: work-group g owns rows g*ROWS .. g*ROWS+ROWS-1; work-item
// t visits columns t, t + local_size, ... (coalesced), each x_j serving ROWS
// rows.  Kahan-compensated float partial sums per work-item, then a float
// tree reduction in local memory (the same scheme as the Warp kernel).

#define NACC (ROWS * WIDTH)
#include "reduce.h"

__kernel void block_matvec_rows(__global const float *A, __global const float *X, __global float *Y,
                                const int r, const int n)
{
    __local float red[NACC * MAX_WG];
    const int lane = get_local_id(0);
    const int wg = get_local_size(0);
    const int i0 = get_group_id(0) * ROWS;
    int ri[ROWS];
    for (int q = 0; q < ROWS; ++q) ri[q] = min(i0 + q, r - 1);  // a last odd row is computed twice
    float s[NACC], comp[NACC];
    for (int a = 0; a < NACC; ++a) { s[a] = 0.0f; comp[a] = 0.0f; }
    for (int j = lane; j < n; j += wg) {
        float xj[WIDTH];
        for (int c = 0; c < WIDTH; ++c) xj[c] = X[(size_t)j * WIDTH + c];
        for (int q = 0; q < ROWS; ++q) {
            const float a_ij = A[(size_t)ri[q] * (size_t)n + (size_t)j];
            for (int c = 0; c < WIDTH; ++c) kahan_add(&s[q * WIDTH + c], &comp[q * WIDTH + c], a_ij * xj[c]);
        }
    }
    tree_reduce(red, s, comp, NACC, lane, wg);
    if (lane == 0) {
        for (int q = 0; q < ROWS; ++q) {
            const int i = i0 + q;
            if (i >= r) break;
            for (int c = 0; c < WIDTH; ++c) Y[(size_t)i * WIDTH + c] = red[(q * WIDTH + c) * MAX_WG];
        }
    }
}

// out = A * A elementwise over r*n entries (out may alias A).  flags[0] counts the
// entries that are NaN, inf or negative; flags[1] holds the bits of max |A_ii|
// (non-negative floats order like their int bits, so atomic_max on ints works).
__kernel void square_into(__global const float *A, __global float *out, const int n, __global int *flags)
{
    const size_t at = get_global_id(0);
    const float v = A[at];
    if (!(v >= 0.0f && v <= 3.0e38f)) atomic_inc(&flags[0]);
    const size_t i = at / (size_t)n, j = at % (size_t)n;
    if (i == j) atomic_max(&flags[1], as_int(fabs(v)));
    out[at] = v * v;
}
