// Shared by the row-streaming kernels (dense.cl, smacof.cl); included textually by
// canonforms.kernels.device.opencl_program (`#include "reduce.h"`).  Needs MAX_WG.

// Kahan step: comp carries the low-order bits that the float sum s + v drops
inline void kahan_add(float *s, float *comp, const float v)
{
    const float y = v - *comp;
    const float t = *s + y;
    *comp = (t - *s) - y;
    *s = t;
}

// Work-group tree reduction of each work-item's nacc compensated sums: on return
// red[a * MAX_WG] holds the group's sum a (every work-item must call it; power-of-two wg)
inline void tree_reduce(__local float *red, const float *s, const float *comp, const int nacc,
                        const int lane, const int wg)
{
    for (int a = 0; a < nacc; ++a) red[a * MAX_WG + lane] = s[a] - comp[a];
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int step = wg / 2; step > 0; step >>= 1) {
        if (lane < step)
            for (int a = 0; a < nacc; ++a) red[a * MAX_WG + lane] += red[a * MAX_WG + lane + step];
        barrier(CLK_LOCAL_MEM_FENCE);
    }
}
