// Projected-area scores of many rotations: OpenCL twin of kernels/pose.py.
// s[r] = sum_f sum_a |N[f] . R[r, a, :]|, one work-group per rotation striding over the faces,
// then a tree reduction in local memory (no atomics: deterministic).
// Prepended by the launcher: USE_FP64 (1: double accumulators; 0: double-float pairs of floats,
// for devices without fp64) and WG (work-group size, a power of two).
// No contraction: each projection is (x a + y b) + z c rounded in float32 exactly as numpy does,
// and the TwoSum error terms below must not be fused away.
#pragma OPENCL FP_CONTRACT OFF
#if USE_FP64
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
#endif

#if !USE_FP64
// error-free sum of two floats (Knuth's TwoSum): s + e == a + b exactly
inline float2 two_sum(float a, float b)
{
    const float s = a + b;
    const float bp = s - a;
    const float e = (a - (s - bp)) + (b - bp);
    return (float2)(s, e);
}

// double-float accumulate: (hi, lo) += x
inline float2 df_add1(float2 acc, float x)
{
    const float2 t = two_sum(acc.x, x);
    return two_sum(t.x, t.y + acc.y);
}

// double-float sum of two pairs
inline float2 df_add(float2 a, float2 b)
{
    const float2 t = two_sum(a.x, b.x);
    return two_sum(t.x, t.y + a.y + b.y);
}
#endif

__kernel __attribute__((reqd_work_group_size(WG, 1, 1)))
void projected_area_scores(__global const float* N,   // (m, 3) area-weighted face normals
                           const int start, const int stop,  // face range
                           __global const float* M,   // (k, 9) rotations, row-major, float32
                           __global void* out_raw)    // (k,) double, or (k, 2) float (hi, lo)
{
    const int r = get_group_id(0);
    const int lane = get_local_id(0);
    __global const float* R = M + (long)r * 9;
    const float a00 = R[0], a01 = R[1], a02 = R[2];
    const float a10 = R[3], a11 = R[4], a12 = R[5];
    const float a20 = R[6], a21 = R[7], a22 = R[8];
#if USE_FP64
    double acc = 0.0;
#else
    float2 acc = (float2)(0.0f, 0.0f);
#endif
    for (int f = start + lane; f < stop; f += WG) {
        const float x = N[3 * (long)f], y = N[3 * (long)f + 1], z = N[3 * (long)f + 2];
        const float p0 = x * a00 + y * a01 + z * a02;
        const float p1 = x * a10 + y * a11 + z * a12;
        const float p2 = x * a20 + y * a21 + z * a22;
#if USE_FP64
        acc += (double)fabs(p0) + (double)fabs(p1) + (double)fabs(p2);
#else
        acc = df_add1(acc, fabs(p0));
        acc = df_add1(acc, fabs(p1));
        acc = df_add1(acc, fabs(p2));
#endif
    }
#if USE_FP64
    __local double buf[WG];
    buf[lane] = acc;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int h = WG / 2; h > 0; h >>= 1) {
        if (lane < h) buf[lane] += buf[lane + h];
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    if (lane == 0) ((__global double*)out_raw)[r] = buf[0];
#else
    __local float2 buf[WG];
    buf[lane] = acc;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int h = WG / 2; h > 0; h >>= 1) {
        if (lane < h) buf[lane] = df_add(buf[lane], buf[lane + h]);
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    if (lane == 0) vstore2(buf[0], r, (__global float*)out_raw);
#endif
}
