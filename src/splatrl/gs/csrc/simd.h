/* 8-lane float / int vectors of the C kernels of splatrl.gs (raster.c, appearance.c). GCC/Clang
 * vector extensions: compiled to AVX2 with -mavx2, to NEON or scalar code elsewhere. Every lane is
 * the same IEEE operation as the scalar code would do (no contraction into FMAs: -std=c11), so a
 * kernel that computes 8 values at a time gives the bits of one that computes them one by one. */
#ifndef SPLATRL_GS_SIMD_H
#define SPLATRL_GS_SIMD_H

#include <math.h>
#include <stdint.h>

#define V8 8 /* lanes */

typedef float v8f __attribute__((vector_size(32)));
typedef int32_t v8i __attribute__((vector_size(32)));

static inline v8f vsplat(float f) { return (v8f){f, f, f, f, f, f, f, f}; }
static inline v8i vsplati(int32_t i) { return (v8i){i, i, i, i, i, i, i, i}; }
/* lane-wise m ? a : b for a mask m of all-ones / all-zeros lanes (comparison results) */
static inline v8f vsel(v8i m, v8f a, v8f b) { return (v8f)(((v8i)a & m) | ((v8i)b & ~m)); }
static inline v8i vseli(v8i m, v8i a, v8i b) { return (a & m) | (b & ~m); }
#ifdef __AVX__
/* one movemask instead of a chain of lane extracts (the masks are hit once per entry and pixel group) */
static inline int vany(v8i m) { return __builtin_ia32_movmskps256((v8f)m) != 0; }
static inline int vall(v8i m) { return __builtin_ia32_movmskps256((v8f)m) == 0xFF; }
static inline v8f vsqrt(v8f x) { return __builtin_ia32_sqrtps256(x); }
#else
static inline int vany(v8i m) {
    int r = 0;
    for (int l = 0; l < V8; ++l) r |= m[l];
    return r != 0;
}
static inline int vall(v8i m) {
    int r = -1;
    for (int l = 0; l < V8; ++l) r &= m[l];
    return r != 0;
}
static inline v8f vsqrt(v8f x) {
    for (int l = 0; l < V8; ++l) x[l] = sqrtf(x[l]);
    return x;
}
#endif
/* lane sum as a pairwise tree of shuffles (a fixed order: results do not depend on threads) */
static inline float vhsum(v8f v) {
    typedef float v4f __attribute__((vector_size(16)));
    v4f q = __builtin_shufflevector(v, v, 0, 1, 2, 3) + __builtin_shufflevector(v, v, 4, 5, 6, 7);
    q = q + __builtin_shufflevector(q, q, 2, 3, 0, 1);
    return q[0] + q[1];
}

/* Lanes j < m of p[0..7] (0 beyond), and their store: never touches p[m..7]. */
static inline v8f vload_masked(const float *p, int m) {
    v8f v;
    if (m >= V8) {
        __builtin_memcpy(&v, p, sizeof v);
        return v;
    }
#ifdef __AVX__
    return __builtin_ia32_maskloadps256((const v8f *)p, (v8i){0, 1, 2, 3, 4, 5, 6, 7} < vsplati(m));
#else
    v = vsplat(0.0f);
    for (int j = 0; j < m; ++j) v[j] = p[j];
    return v;
#endif
}
static inline void vstore_masked(float *p, int m, v8f v) {
    if (m >= V8) {
        __builtin_memcpy(p, &v, sizeof v);
        return;
    }
#ifdef __AVX__
    __builtin_ia32_maskstoreps256((v8f *)p, (v8i){0, 1, 2, 3, 4, 5, 6, 7} < vsplati(m), v);
#else
    for (int j = 0; j < m; ++j) p[j] = v[j];
#endif
}

/* r[j][l] <- r[l][j]: 8x8 transpose (unpack, shuffle within and across 128-bit halves). */
static inline void vtranspose8(v8f *r) {
    v8f t[8], u[8];
    for (int i = 0; i < 8; i += 2) {
        t[i] = __builtin_shufflevector(r[i], r[i + 1], 0, 8, 1, 9, 4, 12, 5, 13);
        t[i + 1] = __builtin_shufflevector(r[i], r[i + 1], 2, 10, 3, 11, 6, 14, 7, 15);
    }
    for (int i = 0; i < 8; i += 4)
        for (int h = 0; h < 2; ++h) {
            u[i + 2 * h] = __builtin_shufflevector(t[i + h], t[i + 2 + h], 0, 1, 8, 9, 4, 5, 12, 13);
            u[i + 2 * h + 1] = __builtin_shufflevector(t[i + h], t[i + 2 + h], 2, 3, 10, 11, 6, 7, 14, 15);
        }
    for (int i = 0; i < 4; ++i) {
        r[i] = __builtin_shufflevector(u[i], u[i + 4], 0, 1, 2, 3, 8, 9, 10, 11);
        r[i + 4] = __builtin_shufflevector(u[i], u[i + 4], 4, 5, 6, 7, 12, 13, 14, 15);
    }
}

/* Records of `stride` floats, nl (1..8) of them from p (lanes beyond nl repeat the last record):
 * out[f][l] = field f of record l for f < nf (nf <= stride). Read 8 fields at a time per record
 * (masked to the fields below nf: nothing past them is read) and transposed. */
static inline void vload_fields(const float *p, int64_t stride, int nf, int nl, v8f *out) {
    for (int f0 = 0; f0 < nf; f0 += V8) {
        v8f rows[V8];
        const int m = nf - f0 < V8 ? nf - f0 : V8;
        for (int l = 0; l < V8; ++l) rows[l] = vload_masked(p + (l < nl ? l : nl - 1) * stride + f0, m);
        vtranspose8(rows);
        if (m == V8)
            for (int j = 0; j < V8; ++j) out[f0 + j] = rows[j];
        else
            for (int j = 0; j < m; ++j) out[f0 + j] = rows[j];
    }
}

/* The inverse: field f < nf of record l < nl from in[f][l]; fields nf.. of a record are untouched. */
static inline void vstore_fields(float *p, int64_t stride, int nf, int nl, const v8f *in) {
    for (int f0 = 0; f0 < nf; f0 += V8) {
        v8f rows[V8];
        for (int j = 0; j < V8; ++j) rows[j] = f0 + j < nf ? in[f0 + j] : vsplat(0.0f);
        vtranspose8(rows);
        const int m = nf - f0 < V8 ? nf - f0 : V8;
        for (int l = 0; l < nl; ++l) vstore_masked(p + l * stride + f0, m, rows[l]);
    }
}

/* Contiguous lanes l < n of p[0..7] (the last repeated beyond n), and their store. */
static inline v8f vload_n(const float *p, int n) {
    v8f v = vload_masked(p, n);
    for (int l = n; l < V8; ++l) v[l] = v[n - 1];
    return v;
}
static inline void vstore_n(float *p, int n, v8f v) { vstore_masked(p, n, v); }

/* x, y, z [8] of n (1..8) consecutive triples from p (lanes beyond n repeat the last), and their
 * store: AoS [n, 3] <-> SoA, by shuffles of three 8-float blocks when n is 8. */
static inline void vload3(const float *p, int n, v8f *x, v8f *y, v8f *z) {
    if (n < V8) {
        v8f t[3];
        vload_fields(p, 3, 3, n, t);
        *x = t[0], *y = t[1], *z = t[2];
        return;
    }
    v8f m0, m1, m2;
    __builtin_memcpy(&m0, p, sizeof m0), __builtin_memcpy(&m1, p + 8, sizeof m1), __builtin_memcpy(&m2, p + 16, sizeof m2);
    const v8f a = __builtin_shufflevector(m0, m1, 0, 3, 6, 9, 12, 15, 1, 4), b = __builtin_shufflevector(m0, m1, 7, 10, 13, 2, 5, 8, 11, 14);
    *x = __builtin_shufflevector(a, m2, 0, 1, 2, 3, 4, 5, 10, 13);
    *y = __builtin_shufflevector(a, b, 6, 7, 8, 9, 10, 0, 0, 0);
    *y = __builtin_shufflevector(*y, m2, 0, 1, 2, 3, 4, 8, 11, 14);
    *z = __builtin_shufflevector(b, m2, 3, 4, 5, 6, 7, 9, 12, 15);
}
static inline void vstore3(float *p, int n, v8f x, v8f y, v8f z) {
    if (n < V8) {
        const v8f t[3] = {x, y, z};
        vstore_fields(p, 3, 3, n, t);
        return;
    }
    /* m0 = x0 y0 z0 x1 y1 z1 x2 y2, m1 = z2 x3 y3 z3 x4 y4 z4 x5, m2 = y5 z5 x6 y6 z6 x7 y7 z7 */
    const v8f xy = __builtin_shufflevector(x, y, 0, 8, 1, 9, 2, 10, 3, 11), xy2 = __builtin_shufflevector(x, y, 4, 12, 5, 13, 6, 14, 7, 15);
    const v8f m0 = __builtin_shufflevector(xy, z, 0, 1, 8, 2, 3, 9, 4, 5);
    const v8f m1a = __builtin_shufflevector(xy, z, 10, 6, 7, 11, 0, 0, 0, 0);
    const v8f m1 = __builtin_shufflevector(m1a, xy2, 0, 1, 2, 3, 8, 9, 0, 10);
    const v8f m1b = __builtin_shufflevector(m1, z, 0, 1, 2, 3, 4, 5, 12, 7);
    const v8f m2a = __builtin_shufflevector(xy2, z, 3, 13, 4, 5, 14, 6, 7, 15);
    __builtin_memcpy(p, &m0, sizeof m0), __builtin_memcpy(p + 8, &m1b, sizeof m1b), __builtin_memcpy(p + 16, &m2a, sizeof m2a);
}

#endif
