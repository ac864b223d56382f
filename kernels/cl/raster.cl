// Orthographic depth rasteriser: OpenCL twin of kernels/raster.py::_raster_kernel.
// One work-item per (triangle, view); conventions are documented in kernels/raster.py.
// The depth buffer holds non-negative floats, whose bit patterns read as int order
// like the floats, so the z-buffer minimum is an integer atomic_min on the bits.
// Contraction into FMA is switched off so that edge functions of a shared edge
// are bit-identical in both triangles whatever the compiler does.
#pragma OPENCL FP_CONTRACT OFF

// widening of the per-row column span, in pixels: far above float32 rounding of the
// crossing point (the per-pixel edge test, not the span, decides coverage)
#define SPAN_PAD 0.01f

inline float edge_fn(float ax, float ay, float bx, float by, float px, float py)
{
    return (bx - ax) * (py - ay) - (by - ay) * (px - ax);
}

inline float tie_sign(float ax, float ay, float bx, float by)
{
    // sign of the edge function at p + (eps, eps^2) when it vanishes at p
    if (by != ay) return (by > ay) ? -1.0f : 1.0f;
    return (bx > ax) ? 1.0f : -1.0f;
}

// The edge line crosses row py at px = ax + slope * (py - ay); s * e >= 0 bounds px
// from above (side > 0), from below (side < 0) or not at all (horizontal edge).
inline float2 edge_slope(float ax, float ay, float bx, float by, float s)
{
    const float dy = by - ay;
    if (dy == 0.0f) return (float2)(0.0f, 0.0f);
    return (float2)((bx - ax) / dy, (s * dy > 0.0f) ? 1.0f : -1.0f);
}

inline float2 row_span(float ax, float ay, float2 es, float py, float2 span)
{
    const float x = ax + es.x * (py - ay);
    if (es.y > 0.0f) span.y = fmin(span.y, x + SPAN_PAD);
    else if (es.y < 0.0f) span.x = fmax(span.x, x - SPAN_PAD);
    return span;
}

inline int inside(float e, float s, float tie)
{
    if (e != 0.0f) return s * e > 0.0f;
    return s * tie > 0.0f;
}

__kernel void raster_depth(__global const float* V,     // (n, 3)
                           __global const int* F,       // (m, 3)
                           __global const float* B,     // (k, 3, 3) rows u, w, d
                           const int m,
                           const int res,
                           const float min_area,
                           __global float* depth,       // (k, res, res)
                           const int face_pass,         // 0: depth; 1: face ids
                           __global int* faces)         // (k, res, res) when face_pass
{
    const int t = get_global_id(0);
    const int view = get_global_id(1);
    if (t >= m) return;
    __global const float* b = B + 9 * view;
    const int i0 = F[3 * t], i1 = F[3 * t + 1], i2 = F[3 * t + 2];
    const float3 p0 = (float3)(V[3 * i0], V[3 * i0 + 1], V[3 * i0 + 2]);
    const float3 p1 = (float3)(V[3 * i1], V[3 * i1 + 1], V[3 * i1 + 2]);
    const float3 p2 = (float3)(V[3 * i2], V[3 * i2 + 1], V[3 * i2 + 2]);
    const float3 u = (float3)(b[0], b[1], b[2]);
    const float3 w = (float3)(b[3], b[4], b[5]);
    const float3 d = (float3)(b[6], b[7], b[8]);
    const float hres = (float)res * 0.5f;
    // dot products written out so the summation order matches Warp's
    const float x0 = ((p0.x * u.x + p0.y * u.y + p0.z * u.z) + 1.0f) * hres - 0.5f;
    const float y0 = (1.0f - (p0.x * w.x + p0.y * w.y + p0.z * w.z)) * hres - 0.5f;
    const float x1 = ((p1.x * u.x + p1.y * u.y + p1.z * u.z) + 1.0f) * hres - 0.5f;
    const float y1 = (1.0f - (p1.x * w.x + p1.y * w.y + p1.z * w.z)) * hres - 0.5f;
    const float x2 = ((p2.x * u.x + p2.y * u.y + p2.z * u.z) + 1.0f) * hres - 0.5f;
    const float y2 = (1.0f - (p2.x * w.x + p2.y * w.y + p2.z * w.z)) * hres - 0.5f;
    const float z0 = (1.0f - (p0.x * d.x + p0.y * d.y + p0.z * d.z)) * 0.5f;
    const float z1 = (1.0f - (p1.x * d.x + p1.y * d.y + p1.z * d.z)) * 0.5f;
    const float z2 = (1.0f - (p2.x * d.x + p2.y * d.y + p2.z * d.z)) * 0.5f;

    const float area = edge_fn(x0, y0, x1, y1, x2, y2);
    if (fabs(area) <= min_area) return;
    const float sgn = area > 0.0f ? 1.0f : -1.0f;

    const float fres = (float)(res - 1);
    const float cmin = fmax(ceil(fmin(x0, fmin(x1, x2))), 0.0f);
    const float cmax = fmin(floor(fmax(x0, fmax(x1, x2))), fres);
    const float rmin = fmax(ceil(fmin(y0, fmin(y1, y2))), 0.0f);
    const float rmax = fmin(floor(fmax(y0, fmax(y1, y2))), fres);
    if (cmin > cmax || rmin > rmax) return;

    // canonical endpoint order per edge (smaller column, then smaller row, first)
    // edge A: p1 -> p2, edge B: p2 -> p0, edge C: p0 -> p1
    float ax0 = x1, ay0 = y1, ax1 = x2, ay1 = y2, oA = 1.0f;
    if (x2 < x1 || (x2 == x1 && y2 < y1)) { ax0 = x2; ay0 = y2; ax1 = x1; ay1 = y1; oA = -1.0f; }
    float bx0 = x2, by0 = y2, bx1 = x0, by1 = y0, oB = 1.0f;
    if (x0 < x2 || (x0 == x2 && y0 < y2)) { bx0 = x0; by0 = y0; bx1 = x2; by1 = y2; oB = -1.0f; }
    float cx0 = x0, cy0 = y0, cx1 = x1, cy1 = y1, oC = 1.0f;
    if (x1 < x0 || (x1 == x0 && y1 < y0)) { cx0 = x1; cy0 = y1; cx1 = x0; cy1 = y0; oC = -1.0f; }
    const float tA = tie_sign(ax0, ay0, ax1, ay1);
    const float tB = tie_sign(bx0, by0, bx1, by1);
    const float tC = tie_sign(cx0, cy0, cx1, cy1);
    const float sA = oA * sgn, sB = oB * sgn, sC = oC * sgn;
    const float zlo = fmin(z0, fmin(z1, z2));
    const float zhi = fmax(z0, fmax(z1, z2));

    __global int* bits = (__global int*)depth + (long)view * res * res;
    const float2 esA = edge_slope(ax0, ay0, ax1, ay1, sA);
    const float2 esB = edge_slope(bx0, by0, bx1, by1, sB);
    const float2 esC = edge_slope(cx0, cy0, cx1, cy1, sC);
    const int r0 = (int)rmin, r1 = (int)rmax;
    for (int r = r0; r <= r1; ++r) {
        const float py = (float)r;
        float2 span = (float2)(cmin, cmax);
        span = row_span(ax0, ay0, esA, py, span);
        span = row_span(bx0, by0, esB, py, span);
        span = row_span(cx0, cy0, esC, py, span);
        if (span.x > span.y) continue;
        const int c0 = (int)ceil(span.x), c1 = (int)floor(span.y);
        for (int c = c0; c <= c1; ++c) {
            const float px = (float)c;
            const float eA = edge_fn(ax0, ay0, ax1, ay1, px, py);
            const float eB = edge_fn(bx0, by0, bx1, by1, px, py);
            const float eC = edge_fn(cx0, cy0, cx1, cy1, px, py);
            if (inside(eA, sA, tA) && inside(eB, sB, tB) && inside(eC, sC, tC)) {
                const float l0 = oA * eA, l1 = oB * eB, l2 = oC * eC;
                float z = (l0 * z0 + l1 * z1 + l2 * z2) / (l0 + l1 + l2);
                z = clamp(z, zlo, zhi);
                if (z >= 0.0f && z <= 1.0f) {
                    // +0.0f, never -0.0f: the sign bit would make the int smallest
                    if (!(z > 0.0f)) z = 0.0f;
                    if (face_pass == 0) {
                        atomic_min(bits + r * res + c, as_int(z));
                    } else if (as_int(z) == bits[r * res + c]) {
                        // second pass: the same arithmetic recomputes the winning depth
                        // bit-identically; ties go to the smallest triangle index
                        atomic_min(faces + (long)view * res * res + r * res + c, t);
                    }
                }
            }
        }
    }
}

// The 8-bit image SIFT runs on (retrieval/features.py depth_to_uint8; twin of
// kernels/raster.py::_to_uint8_kernel): near bright, round(255 (1 - d)) half to even,
// clipped to [1, 255] on the surface, background 0.
__kernel void depth_to_uint8(__global const float* depth, __global uchar* img)
{
    const size_t i = get_global_id(0);
    const float d = depth[i];
    uchar v = 0;
    if (d < 1.0f) v = (uchar)clamp(rint(255.0f * (1.0f - d)), 1.0f, 255.0f);
    img[i] = v;
}
