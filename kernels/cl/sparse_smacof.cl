// Sparse-weight Guttman pass: OpenCL twin of kernels/sparse_smacof.py (_guttman_pairs).
//
// The pair list is stored by vertex (CSR): vertex i owns the entries
// offsets[i] .. offsets[i+1]-1, each entry a neighbour nbr[k], a target
// distance delta[k] and a weight w[k] (every pair appears once under each of
// its two vertices).  X and BX are n x 3 row-major floats.  One work-item a
// vertex walks its own entries in storage order: no atomics, so the result
// is reproducible run to run.
//
//   BX_i     = sum_k w_k delta_k / d_k (x_i - x_j)   (terms with d_k = 0 dropped)
//   stress_i = 1/2 sum_k w_k (delta_k - d_k)^2       (each pair is seen twice)

__kernel void guttman_pairs(__global const int *offsets, __global const int *nbr, __global const float *delta,
                            __global const float *w, __global const float *X, __global float *BX,
                            __global float *stress, const int n)
{
    const int i = get_global_id(0);
    if (i >= n) return;
    const float xi0 = X[3 * i], xi1 = X[3 * i + 1], xi2 = X[3 * i + 2];
    float b0 = 0.0f, b1 = 0.0f, b2 = 0.0f, s = 0.0f;
    const int end = offsets[i + 1];
    for (int k = offsets[i]; k < end; ++k) {
        const int j = nbr[k];
        const float e0 = xi0 - X[3 * j], e1 = xi1 - X[3 * j + 1], e2 = xi2 - X[3 * j + 2];
        const float d = sqrt(e0 * e0 + e1 * e1 + e2 * e2);
        const float r = delta[k] - d;
        s += w[k] * r * r;
        if (d > 0.0f) {
            const float c = w[k] * delta[k] / d;
            b0 += c * e0;
            b1 += c * e1;
            b2 += c * e2;
        }
    }
    BX[3 * i] = b0;
    BX[3 * i + 1] = b1;
    BX[3 * i + 2] = b2;
    stress[i] = 0.5f * s;
}
