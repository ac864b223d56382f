/* Geodesic propagation: OpenCL twin of kernels/geodesic/march.py (the march schedule).
 *
 * One work-item per source row runs a label-correcting, heap-ordered march
 * with the point-source (circular wavefront) triangle update; see
 * kernels/geodesic/update.py for the update and kernels/geodesic/topology.py for
 * the packed corner layout (cab = (a, b), geo = (c, x, y, |va|), lb = |vb|).  The operations and
 * their order match the Warp kernel, so both give the same float32 values up to
 * rounding (no fused multiply-add is requested here; the compiler may contract).
 */

#pragma OPENCL FP_CONTRACT OFF

#define GEO_BIG 1.0e30f
#define GEO_HALF_BIG 0.5e30f

inline float corner_value(float da, float db, float4 g, float lb, int tri)
{
    float c = g.x, x = g.y, y = g.z;
    float best = fmin(da + g.w, db + lb);
    if (tri != 0 && c > 0.0f && da < GEO_HALF_BIG && db < GEO_HALF_BIG) {
        /* source abscissa as a product, so that da ~ db >> c keeps its digits */
        float sx = 0.5f * c + (da - db) * (da + db) / (2.0f * c);
        float h2 = (da - sx) * (da + sx);
        if (h2 >= 0.0f) {
            float sy = -sqrt(h2);
            /* the segment s -> v crosses the edge: 0 <= xc <= c multiplied by y - sy > 0,
             * where xc (y - sy) = sx y - sy x (no division; same test as the Warp kernel) */
            float xn = sx * y - sy * x;
            if (xn >= 0.0f && xn <= c * (y - sy)) {
                float dx = x - sx;
                float dy = y - sy;
                best = fmin(best, sqrt(dx * dx + dy * dy));
            }
        }
    }
    return best;
}

/* ties broken by vertex id so that Warp and OpenCL pop in the same order */
inline int heap_less(__global const float *D, int u, int w)
{
    float du = D[u], dw = D[w];
    return du < dw || (du == dw && u < w);
}

inline void heap_sift_up(__global const float *D, __global int *heap, __global int *pos, int i)
{
    int v = heap[i];
    while (i > 0) {
        int p = (i - 1) / 2;
        int q = heap[p];
        if (heap_less(D, v, q)) {
            heap[i] = q;
            pos[q] = i;
            i = p;
        } else {
            break;
        }
    }
    heap[i] = v;
    pos[v] = i;
}

inline void heap_sift_down(__global const float *D, __global int *heap, __global int *pos,
                           int size)
{
    int i = 0;
    int v = heap[0];
    for (;;) {
        int ch = 2 * i + 1;
        if (ch >= size)
            break;
        if (ch + 1 < size && heap_less(D, heap[ch + 1], heap[ch]))
            ch = ch + 1;
        int q = heap[ch];
        if (heap_less(D, q, v)) {
            heap[i] = q;
            pos[q] = i;
            i = ch;
        } else {
            break;
        }
    }
    heap[i] = v;
    pos[v] = i;
}

__kernel void march(__global const int *src_ptr, __global const int *src_idx,
                    __global const int *cv, __global const int2 *cab,
                    __global const float4 *geo, __global const float *lb,
                    __global const int *rel_ptr, __global const int *rel_k,
                    const int n, const int tri, const float rtol,
                    __global float *Dall, __global int *heapall, __global int *posall,
                    __global int *npop)
{
    const int r = get_global_id(0);
    /* size_t offsets: batch * n may exceed 2^31 */
    __global float *D = Dall + (size_t)r * (size_t)n;
    __global int *heap = heapall + (size_t)r * (size_t)n;
    __global int *pos = posall + (size_t)r * (size_t)n;
    for (int v = 0; v < n; ++v) {
        D[v] = GEO_BIG;
        pos[v] = -1;
    }
    int size = 0;
    for (int s = src_ptr[r]; s < src_ptr[r + 1]; ++s) {
        int v = src_idx[s];
        if (pos[v] < 0) {
            D[v] = 0.0f;
            heap[size] = v;
            pos[v] = size;
            heap_sift_up(D, heap, pos, size);
            size += 1;
        }
    }
    int pops = 0;
    while (size > 0) {
        int u = heap[0];
        pos[u] = -1;
        size -= 1;
        pops += 1;
        if (size > 0) {
            heap[0] = heap[size];
            heap_sift_down(D, heap, pos, size);
        }
        /* every corner of u is re-evaluated, popped neighbours too (see the Warp kernel) */
        for (int e = rel_ptr[u]; e < rel_ptr[u + 1]; ++e) {
            int k = rel_k[e];
            int w = cv[k];
            float old = D[w];
            int2 ab = cab[k];
            float val = corner_value(D[ab.x], D[ab.y], geo[k], lb[k], tri);
            if (val < old - rtol * old) {
                D[w] = val;
                int i = pos[w];
                if (i < 0) {
                    /* first reach, or a later improvement of a popped vertex (label correcting) */
                    i = size;
                    heap[i] = w;
                    size += 1;
                }
                heap_sift_up(D, heap, pos, i);
            }
        }
    }
    /* pops / n - 1 = re-insertions per vertex: the price of the non-causal update */
    npop[r] = pops;
}
