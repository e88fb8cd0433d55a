/*
 * The Sun-conditioned appearance of splatrl/gs/model.py (GaussianModel.colors, "sun" mode),
 * forward and hand-written backward (and, for FisherRF's information gain, the channel sums of the
 * squared Jacobian: gs_sun_colors_fisher) in one pass per Gaussian, 8 Gaussians at a time (one per vector
 * lane, simd.h: each lane does the operations of the one-at-a-time form, so the bits are those),
 * parallel over chunks of Gaussians (threads.h). Loaded through ctypes with the rasterizer (same
 * library); the PyTorch version in model.py is the reference the tests compare against. Per
 * Gaussian, with s the unit Sun direction:
 *
 *   v = (cam - mean) / |cam - mean|            unit direction Gaussian -> camera
 *   n = ±normal / |normal|, turned to face v    (thin panels are lit from both sides)
 *   h = (s + v) / |s + v|                       Blinn-Phong half vector
 *   vis = sigmoid(sum_k sun_vis_k Y_k(s))      Y(s) is the same for every Gaussian: an input
 *   lit_c = vis (sigmoid(albedo_c) max(0, n.s) + sigmoid(spec) max(0, n.h)^p)
 *   color_c = max(0, lit_c + sum_{k>=1} B_k(v) sh_rest_{k,c})
 *
 * with B the real SH basis in the 3DGS sign convention, from closed-form constants (degree <= 3).
 * Norms are clamped at 1e-9 and max(0, .) passes the gradient at 0, as the torch ops do.
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "simd.h"
#include "threads.h"

#define NORM_EPS 1e-9f
#define MAX_REST 15 /* SH functions of degrees 1..3 */

/* 3DGS-convention SH constants (Y_lm times (-1)^m), as in the 3DGS and gsplat CUDA code. */
#define C1 0.4886025119029199f
static const float C2[5] = {1.0925484305920792f, -1.0925484305920792f, 0.31539156525252005f,
                            -1.0925484305920792f, 0.5462742152960396f};
static const float C3[7] = {-0.5900435899266435f, 2.890611442640554f, -0.4570457994644658f,
                            0.3731763325901154f,  -0.4570457994644658f, 1.445305721320277f,
                            -0.5900435899266435f};

/* Basis B_1.. B_{(deg+1)^2-1} at unit v (8 directions) into b[], and if db != NULL its gradient as
 * a polynomial of (x, y, z) into db[k][3] (the radial part is removed later by v's normalisation). */
static void sh_rest_basis(int deg, const v8f *v, v8f *b, v8f (*db)[3]) {
    const v8f x = v[0], y = v[1], z = v[2], zero = vsplat(0.0f);
    if (deg < 1) return;
    b[0] = -C1 * y, b[1] = C1 * z, b[2] = -C1 * x;
    if (db) {
        db[0][0] = zero, db[0][1] = vsplat(-C1), db[0][2] = zero;
        db[1][0] = zero, db[1][1] = zero, db[1][2] = vsplat(C1);
        db[2][0] = vsplat(-C1), db[2][1] = zero, db[2][2] = zero;
    }
    if (deg < 2) return;
    const v8f xx = x * x, yy = y * y, zz = z * z, xy = x * y, yz = y * z, xz = x * z;
    b[3] = C2[0] * xy;
    b[4] = C2[1] * yz;
    b[5] = C2[2] * (2.0f * zz - xx - yy);
    b[6] = C2[3] * xz;
    b[7] = C2[4] * (xx - yy);
    if (db) {
        db[3][0] = C2[0] * y, db[3][1] = C2[0] * x, db[3][2] = zero;
        db[4][0] = zero, db[4][1] = C2[1] * z, db[4][2] = C2[1] * y;
        db[5][0] = -2.0f * C2[2] * x, db[5][1] = -2.0f * C2[2] * y, db[5][2] = 4.0f * C2[2] * z;
        db[6][0] = C2[3] * z, db[6][1] = zero, db[6][2] = C2[3] * x;
        db[7][0] = 2.0f * C2[4] * x, db[7][1] = -2.0f * C2[4] * y, db[7][2] = zero;
    }
    if (deg < 3) return;
    b[8] = C3[0] * y * (3.0f * xx - yy);
    b[9] = C3[1] * xy * z;
    b[10] = C3[2] * y * (4.0f * zz - xx - yy);
    b[11] = C3[3] * z * (2.0f * zz - 3.0f * xx - 3.0f * yy);
    b[12] = C3[4] * x * (4.0f * zz - xx - yy);
    b[13] = C3[5] * z * (xx - yy);
    b[14] = C3[6] * x * (xx - 3.0f * yy);
    if (db) {
        db[8][0] = 6.0f * C3[0] * xy, db[8][1] = 3.0f * C3[0] * (xx - yy), db[8][2] = zero;
        db[9][0] = C3[1] * yz, db[9][1] = C3[1] * xz, db[9][2] = C3[1] * xy;
        db[10][0] = -2.0f * C3[2] * xy, db[10][1] = C3[2] * (4.0f * zz - xx - 3.0f * yy), db[10][2] = 8.0f * C3[2] * yz;
        db[11][0] = -6.0f * C3[3] * xz, db[11][1] = -6.0f * C3[3] * yz, db[11][2] = 3.0f * C3[3] * (2.0f * zz - xx - yy);
        db[12][0] = C3[4] * (4.0f * zz - 3.0f * xx - yy), db[12][1] = -2.0f * C3[4] * xy, db[12][2] = 8.0f * C3[4] * xz;
        db[13][0] = 2.0f * C3[5] * xz, db[13][1] = -2.0f * C3[5] * yz, db[13][2] = C3[5] * (xx - yy);
        db[14][0] = 3.0f * C3[6] * (xx - yy), db[14][1] = -6.0f * C3[6] * xy, db[14][2] = zero;
    }
}

/* 1 / (1 + exp(-x)), with the C library's expf lane by lane. */
static inline v8f vsigmoid(v8f x) {
    v8f e;
    for (int l = 0; l < V8; ++l) e[l] = expf(-x[l]);
    return 1.0f / (1.0f + e);
}

/* x^p for x >= 0: by repeated squaring when p is a whole number up to 64 (the default 32 takes five
 * multiplications instead of a powf, to a few ulp of it), else powf. */
static inline v8f vpow_pos(v8f x, float p) {
    if (p >= 0.0f && p <= 64.0f && p == (float)(int)p) {
        v8f r = vsplat(1.0f), b = x;
        for (int e = (int)p; e > 0; e >>= 1, b *= b)
            if (e & 1) r *= b;
        return r;
    }
    for (int l = 0; l < V8; ++l) x[l] = powf(x[l], p);
    return x;
}
static inline v8f dot3(const v8f *a, const v8f *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

/* x / max(|x|, eps) into u; returns |x|. */
static inline v8f normalise3(const v8f *x, v8f *u) {
    const v8f len = vsqrt(dot3(x, x)), den = vsel(len < NORM_EPS, vsplat(NORM_EPS), len);
    for (int i = 0; i < 3; ++i) u[i] = x[i] / den;
    return len;
}

/* Gradient w.r.t. x of u = x / max(|x|, eps) given g = dL/du (len = |x|), into gx. */
static inline void normalise3_backward(const v8f *u, v8f len, const v8f *g, v8f *gx) {
    const v8i small = len < NORM_EPS;
    const v8f ug = dot3(u, g);
    for (int i = 0; i < 3; ++i) gx[i] = vsel(small, g[i] / NORM_EPS, (g[i] - u[i] * ug) / len);
}

typedef struct {
    const float *means, *normals, *albedo_logits, *spec_logits, *sun_vis, *vis_basis, *sh_rest;
    const float *cam, *sun;
    int n_vis, n_rest_stored, deg;
    float exponent;
} SunInputs;

/* Per-Gaussian forward values the backward needs again: SUN_STATE_FIELDS fields per Gaussian in
 * the state array [n, SUN_STATE_FIELDS], held block by block (state_block): 8 Gaussians' field in
 * one load. */
enum {
    ST_V = 0, ST_VIEW_LEN = 3, ST_N0 = 4, ST_NRM_LEN = 7, ST_H = 8, ST_HR_LEN = 11, ST_NDL_RAW, ST_NH_RAW, ST_NH, ST_PW,
    ST_KS, ST_VIS, ST_ALB, ST_X = ST_ALB + 3, ST_FLIP = ST_X + 3, SUN_STATE_FIELDS
};

typedef struct {
    v8f v[3], view_len, n0[3], nrm_len, h[3], hr_len, ndl_raw, nh_raw, nh, pw, ks, vis, alb[3], x[3];
    v8f flip; /* the mask n0.v < 0 (all-ones lanes), kept as floats like every field */
} SunState;

/* The forward of the nl (1..8) Gaussians g.. (lanes beyond nl repeat the last one). */
static void sun_state(const SunInputs *in, int64_t g, int nl, SunState *st) {
    const float *s = in->sun;
    v8f d[3], b[MAX_REST], res[3] = {vsplat(0.0f), vsplat(0.0f), vsplat(0.0f)}, n[3], nrm[3], R[3 * MAX_REST];
    vload3(in->means + 3 * g, nl, &d[0], &d[1], &d[2]);
    for (int i = 0; i < 3; ++i) d[i] = in->cam[i] - d[i];
    st->view_len = normalise3(d, st->v);
    const int na = (in->deg + 1) * (in->deg + 1) - 1;
    sh_rest_basis(in->deg, st->v, b, NULL);
    vload_fields(in->sh_rest + g * in->n_rest_stored * 3, (int64_t)in->n_rest_stored * 3, 3 * na, nl, R);
    for (int k = 0; k < na; ++k)
        for (int c = 0; c < 3; ++c) res[c] += b[k] * R[3 * k + c];
    vload3(in->normals + 3 * g, nl, &nrm[0], &nrm[1], &nrm[2]);
    st->nrm_len = normalise3(nrm, st->n0);
    const v8i flip = dot3(st->n0, st->v) < 0.0f;
    st->flip = (v8f)flip;
    for (int i = 0; i < 3; ++i) n[i] = vsel(flip, -st->n0[i], st->n0[i]);
    const v8f sv[3] = {vsplat(s[0]), vsplat(s[1]), vsplat(s[2])};
    st->ndl_raw = dot3(n, sv);
    const v8f ndl = vsel(st->ndl_raw < 0.0f, vsplat(0.0f), st->ndl_raw);
    const v8f hr[3] = {s[0] + st->v[0], s[1] + st->v[1], s[2] + st->v[2]};
    st->hr_len = normalise3(hr, st->h);
    st->nh_raw = dot3(n, st->h);
    st->nh = vsel(st->nh_raw < 0.0f, vsplat(0.0f), st->nh_raw);
    st->ks = vsigmoid(vload_n(in->spec_logits + g, nl));
    st->pw = vpow_pos(st->nh, in->exponent);
    const v8f spec = st->ks * st->pw;
    v8f zv = vsplat(0.0f), alb[3];
    for (int k0 = 0; k0 < in->n_vis; k0 += V8) { /* 8 coefficients at a time */
        v8f w[V8];
        const int m = in->n_vis - k0 < V8 ? in->n_vis - k0 : V8;
        vload_fields(in->sun_vis + g * in->n_vis + k0, in->n_vis, m, nl, w);
        for (int k = 0; k < m; ++k) zv += w[k] * in->vis_basis[k0 + k];
    }
    st->vis = vsigmoid(zv);
    vload3(in->albedo_logits + 3 * g, nl, &alb[0], &alb[1], &alb[2]);
    for (int c = 0; c < 3; ++c) {
        st->alb[c] = vsigmoid(alb[c]);
        st->x[c] = st->vis * (st->alb[c] * ndl + spec) + res[c];
    }
}

/* The state's fields in the order of the field enum, for storing and loading. */
static void state_fields(SunState *st, v8f **f) {
    for (int i = 0; i < 3; ++i) f[ST_V + i] = &st->v[i], f[ST_N0 + i] = &st->n0[i], f[ST_H + i] = &st->h[i];
    for (int c = 0; c < 3; ++c) f[ST_ALB + c] = &st->alb[c], f[ST_X + c] = &st->x[c];
    f[ST_VIEW_LEN] = &st->view_len, f[ST_NRM_LEN] = &st->nrm_len, f[ST_HR_LEN] = &st->hr_len;
    f[ST_NDL_RAW] = &st->ndl_raw, f[ST_NH_RAW] = &st->nh_raw, f[ST_NH] = &st->nh, f[ST_PW] = &st->pw;
    f[ST_KS] = &st->ks, f[ST_VIS] = &st->vis, f[ST_FLIP] = &st->flip;
}

int gs_sun_state_floats(void) { return SUN_STATE_FIELDS; }

/* Where the state of Gaussians g.. g + 7 (g a multiple of V8) lies: field f of the block's Gaussian
 * l at block[f stride + l], stride V8, or for the last, partial block of n the Gaussians it has. */
static float *state_block(float *state, int64_t n, int64_t g, int *stride) {
    *stride = n - g < V8 ? (int)(n - g) : V8;
    return state + g * SUN_STATE_FIELDS;
}

#define SUN_CHUNK 256 /* Gaussians per work item (a multiple of V8: items begin at blocks) */

/* One call's arguments (forward or backward), for its work items. */
typedef struct {
    SunInputs in;
    int64_t n;
    float *colors, *state;
    const float *g_colors;
    float *g_means, *g_normals, *g_albedo_logits, *g_spec_logits, *g_sun_vis, *g_sh_rest;
    float *sq, *jac_means; /* gs_sun_colors_fisher's outputs */
} SunJob;

static void sun_forward_range(void *ctx, int64_t begin, int64_t end) {
    const SunJob *job = (const SunJob *)ctx;
    for (int64_t g = begin; g < end; g += V8) {
        const int nl = end - g < V8 ? (int)(end - g) : V8;
        SunState st;
        v8f *f[SUN_STATE_FIELDS];
        sun_state(&job->in, g, nl, &st);
        state_fields(&st, f);
        int stride;
        float *blk = state_block(job->state, job->n, g, &stride);
        for (int k = 0; k < SUN_STATE_FIELDS; ++k) vstore_n(blk + k * stride, nl, *f[k]);
        v8f col[3];
        for (int c = 0; c < 3; ++c) col[c] = vsel(st.x[c] < 0.0f, vsplat(0.0f), st.x[c]);
        vstore3(job->colors + 3 * g, nl, col[0], col[1], col[2]);
    }
}

/* colors [n,3]. Inputs: means, normals, albedo_logits [n,3]; spec_logits [n]; sun_vis [n,n_vis];
 * vis_basis [n_vis] (real SH of the Sun direction); sh_rest [n,n_rest_stored,3] of which the first
 * (deg+1)^2-1 rows are used; cam [3] camera centre (m); sun [3] unit Sun direction.
 * state [n, gs_sun_state_floats()] receives what the backward needs (saves recomputing it). */
void gs_sun_colors_forward(int64_t n, const float *means, const float *normals, const float *albedo_logits,
                           const float *spec_logits, const float *sun_vis, int n_vis, const float *vis_basis,
                           const float *sh_rest, int n_rest_stored, int deg, const float *cam, const float *sun,
                           float exponent, float *colors, float *state, int nthreads) {
    SunJob job = {.in = {means, normals, albedo_logits, spec_logits, sun_vis, vis_basis, sh_rest, cam, sun, n_vis,
                         n_rest_stored, deg, exponent},
                  .n = n, .colors = colors, .state = state};
    gs_parallel_range(nthreads, n, SUN_CHUNK, sun_forward_range, &job);
}

/* The gradients of the colours of one block of Gaussians w.r.t. their parameters: means, normals,
 * albedo_logits [3]; spec_logits; z = sum_k sun_vis_k Y_k(s) (sun_vis_k's is z's times Y_k(s), the
 * vis_basis); sh_rest [3 * MAX_REST] (row k, channel c at 3 k + c; the active rows only). */
typedef struct {
    v8f means[3], normals[3], alb[3], spec, z, rest[3 * MAX_REST];
} SunGrads;

/* The backward of the nl (1..8) Gaussians g.. with forward state st, from the gradient g_colors[3]
 * w.r.t. their colours (max(0, x) passes it where x >= 0), into gr. */
static void sun_grads(const SunInputs *in, int64_t g, int nl, const SunState *st, const v8f *g_colors, SunGrads *gr) {
    const float *s = in->sun, exponent = in->exponent;
    const int na = (in->deg + 1) * (in->deg + 1) - 1;
    const int64_t rs = (int64_t)in->n_rest_stored * 3;
    v8f gx[3];
    for (int c = 0; c < 3; ++c) gx[c] = vsel(st->x[c] >= 0.0f, g_colors[c], vsplat(0.0f));
    /* view-dependent residual */
    v8f gv[3] = {vsplat(0.0f), vsplat(0.0f), vsplat(0.0f)};
    if (na > 0) {
        v8f b[MAX_REST], db[MAX_REST][3], R[3 * MAX_REST];
        sh_rest_basis(in->deg, st->v, b, db);
        vload_fields(in->sh_rest + g * rs, rs, 3 * na, nl, R);
        for (int k = 0; k < na; ++k) {
            v8f gb = vsplat(0.0f);
            for (int c = 0; c < 3; ++c) {
                gr->rest[3 * k + c] = b[k] * gx[c];
                gb += R[3 * k + c] * gx[c];
            }
            for (int i = 0; i < 3; ++i) gv[i] += gb * db[k][i];
        }
    }
    /* lit = vis (albedo ndl + spec) */
    const v8f ndl = vsel(st->ndl_raw < 0.0f, vsplat(0.0f), st->ndl_raw), spec = st->ks * st->pw;
    v8f g_vis = vsplat(0.0f), g_ndl = vsplat(0.0f), g_spec = vsplat(0.0f);
    for (int c = 0; c < 3; ++c) {
        g_vis += gx[c] * (st->alb[c] * ndl + spec);
        g_ndl += gx[c] * st->alb[c];
        g_spec += gx[c];
        gr->alb[c] = gx[c] * st->vis * ndl * st->alb[c] * (1.0f - st->alb[c]);
    }
    g_ndl *= st->vis, g_spec *= st->vis;
    gr->z = g_vis * st->vis * (1.0f - st->vis);
    gr->spec = g_spec * st->pw * st->ks * (1.0f - st->ks);
    const v8f g_nh = vsel(st->nh_raw >= 0.0f, g_spec * st->ks * exponent * vpow_pos(st->nh, exponent - 1.0f), vsplat(0.0f));
    const v8f g_ndl_raw = vsel(st->ndl_raw >= 0.0f, g_ndl, vsplat(0.0f));
    /* n.h and n.s with n = ±n0; h = normalise(s + v) */
    const v8f sign = vsel((v8i)st->flip, vsplat(-1.0f), vsplat(1.0f));
    v8f g_n0[3], g_h[3], g_hr[3], gd[3];
    for (int i = 0; i < 3; ++i) {
        g_n0[i] = sign * (g_nh * st->h[i] + g_ndl_raw * s[i]);
        g_h[i] = g_nh * sign * st->n0[i];
    }
    normalise3_backward(st->h, st->hr_len, g_h, g_hr);
    for (int i = 0; i < 3; ++i) gv[i] += g_hr[i];
    normalise3_backward(st->n0, st->nrm_len, g_n0, gr->normals);
    normalise3_backward(st->v, st->view_len, gv, gd);
    for (int i = 0; i < 3; ++i) gr->means[i] = -gd[i];
}

static void sun_backward_range(void *ctx, int64_t begin, int64_t end) {
    const SunJob *job = (const SunJob *)ctx;
    const int n_vis = job->in.n_vis, n_rest_stored = job->in.n_rest_stored, deg = job->in.deg;
    const float *vis_basis = job->in.vis_basis;
    const int na = (deg + 1) * (deg + 1) - 1;
    const int64_t rs = (int64_t)n_rest_stored * 3;
    for (int64_t g = begin; g < end; g += V8) {
        const int nl = end - g < V8 ? (int)(end - g) : V8;
        SunState state, *st = &state;
        v8f *f[SUN_STATE_FIELDS];
        state_fields(st, f);
        int stride;
        const float *blk = state_block(job->state, job->n, g, &stride);
        for (int k = 0; k < SUN_STATE_FIELDS; ++k) *f[k] = vload_n(blk + k * stride, nl);
        v8f gx[3];
        vload3(job->g_colors + 3 * g, nl, &gx[0], &gx[1], &gx[2]);
        SunGrads gr;
        sun_grads(&job->in, g, nl, st, gx, &gr);
        float *gR = job->g_sh_rest + g * rs;
        if (na > 0) vstore_fields(gR, rs, 3 * na, nl, gr.rest);
        for (int l = 0; l < nl; ++l) memset(gR + l * rs + 3 * na, 0, sizeof(float) * (size_t)(n_rest_stored - na) * 3);
        vstore3(job->g_albedo_logits + 3 * g, nl, gr.alb[0], gr.alb[1], gr.alb[2]);
        for (int k0 = 0; k0 < n_vis; k0 += V8) { /* 8 coefficients at a time */
            v8f gw[V8];
            const int m = n_vis - k0 < V8 ? n_vis - k0 : V8;
            for (int k = 0; k < m; ++k) gw[k] = gr.z * vis_basis[k0 + k];
            vstore_fields(job->g_sun_vis + g * n_vis + k0, n_vis, m, nl, gw);
        }
        vstore_n(job->g_spec_logits + g, nl, gr.spec);
        vstore3(job->g_normals + 3 * g, nl, gr.normals[0], gr.normals[1], gr.normals[2]);
        vstore3(job->g_means + 3 * g, nl, gr.means[0], gr.means[1], gr.means[2]);
    }
}

/* Gradients (overwritten) w.r.t. every input parameter from g_colors [n,3], given the forward's
 * state; g_sh_rest rows beyond the active degree are zero (as autograd gives for an unused slice). */
void gs_sun_colors_backward(int64_t n, int n_vis, const float *vis_basis,
                            const float *sh_rest, int n_rest_stored, int deg, const float *sun, float exponent,
                            const float *state, const float *g_colors, float *g_means, float *g_normals,
                            float *g_albedo_logits, float *g_spec_logits, float *g_sun_vis, float *g_sh_rest,
                            int nthreads) {
    SunJob job = {.in = {.vis_basis = vis_basis, .sh_rest = sh_rest, .sun = sun, .n_vis = n_vis,
                         .n_rest_stored = n_rest_stored, .deg = deg, .exponent = exponent},
                  .n = n, .state = (float *)state, .g_colors = g_colors, .g_means = g_means, .g_normals = g_normals,
                  .g_albedo_logits = g_albedo_logits, .g_spec_logits = g_spec_logits, .g_sun_vis = g_sun_vis,
                  .g_sh_rest = g_sh_rest};
    gs_parallel_range(nthreads, n, SUN_CHUNK, sun_backward_range, &job);
}

/* infer.c includes this file for its helpers with the entry points above renamed (the library has
 * them from here); the Fisher entry point below is compiled here only, as infer.c has no use for it. */
#ifndef gs_sun_colors_forward
static void sun_fisher_range(void *ctx, int64_t begin, int64_t end) {
    const SunJob *job = (const SunJob *)ctx;
    const int n_vis = job->in.n_vis, deg = job->in.deg, na = (deg + 1) * (deg + 1) - 1;
    const float *vis_basis = job->in.vis_basis;
    const int64_t rs = (int64_t)job->in.n_rest_stored * 3, n_cols = 10 + n_vis + rs;
    const v8f zero = vsplat(0.0f);
    for (int64_t g = begin; g < end; g += V8) {
        const int nl = end - g < V8 ? (int)(end - g) : V8;
        SunState st;
        sun_state(&job->in, g, nl, &st);
        v8f col[3];
        for (int c = 0; c < 3; ++c) col[c] = vsel(st.x[c] < 0.0f, zero, st.x[c]);
        vstore3(job->colors + 3 * g, nl, col[0], col[1], col[2]);
        /* sums over the channels of the squared gradients: means, normals, albedo (3 each), spec;
         * the active sh_rest rows; sun_vis_k's from z's gradient per channel at the store */
        v8f sq[10], sq_rest[3 * MAX_REST], z[3], jm[9];
        for (int k = 0; k < 10; ++k) sq[k] = zero;
        for (int k = 0; k < 3 * na; ++k) sq_rest[k] = zero;
        for (int ch = 0; ch < 3; ++ch) {
            v8f one_hot[3] = {zero, zero, zero};
            one_hot[ch] = vsplat(1.0f);
            SunGrads gr;
            sun_grads(&job->in, g, nl, &st, one_hot, &gr);
            for (int i = 0; i < 3; ++i) {
                sq[i] += gr.means[i] * gr.means[i];
                sq[3 + i] += gr.normals[i] * gr.normals[i];
                sq[6 + i] += gr.alb[i] * gr.alb[i];
                jm[3 * ch + i] = gr.means[i];
            }
            sq[9] += gr.spec * gr.spec;
            for (int k = 0; k < 3 * na; ++k) sq_rest[k] += gr.rest[k] * gr.rest[k];
            z[ch] = gr.z;
        }
        float *out = job->sq + g * n_cols;
        vstore_fields(out, n_cols, 10, nl, sq);
        for (int k0 = 0; k0 < n_vis; k0 += V8) { /* 8 coefficients at a time */
            v8f w[V8];
            const int m = n_vis - k0 < V8 ? n_vis - k0 : V8;
            for (int k = 0; k < m; ++k) {
                w[k] = zero;
                for (int ch = 0; ch < 3; ++ch) {
                    const v8f gk = z[ch] * vis_basis[k0 + k];
                    w[k] += gk * gk;
                }
            }
            vstore_fields(out + 10 + k0, n_cols, m, nl, w);
        }
        if (na > 0) vstore_fields(out + 10 + n_vis, n_cols, 3 * na, nl, sq_rest);
        for (int l = 0; l < nl; ++l) /* the inactive sh_rest rows */
            memset(out + l * n_cols + 10 + n_vis + 3 * na, 0, sizeof(float) * (size_t)(rs - 3 * na));
        vstore_fields(job->jac_means + 9 * g, 9, 9, nl, jm);
    }
}

/* What FisherRF's diagonal (splatrl/reward/fisher.py) needs of the colours' Jacobian, without the
 * Jacobian [n, 3, n_cols] itself: colors [n,3] as gs_sun_colors_forward gives them; sq [n, n_cols]
 * = sum over the channels c of (d color_c / d theta)^2 for theta over means, normals, albedo_logits
 * (3 each), spec_logits, sun_vis (n_vis), sh_rest (n_rest_stored * 3, rows beyond the active degree
 * zero), in that order, n_cols = 10 + n_vis + 3 n_rest_stored; jac_means [n, 3, 3] = d color_c /
 * d mean_j. Each channel's gradients are those of gs_sun_colors_backward from a one-hot g_colors,
 * bit for bit (sun_grads). Inputs as gs_sun_colors_forward's. */
void gs_sun_colors_fisher(int64_t n, const float *means, const float *normals, const float *albedo_logits,
                          const float *spec_logits, const float *sun_vis, int n_vis, const float *vis_basis,
                          const float *sh_rest, int n_rest_stored, int deg, const float *cam, const float *sun,
                          float exponent, float *colors, float *sq, float *jac_means, int nthreads) {
    SunJob job = {.in = {means, normals, albedo_logits, spec_logits, sun_vis, vis_basis, sh_rest, cam, sun, n_vis,
                         n_rest_stored, deg, exponent},
                  .n = n, .colors = colors, .sq = sq, .jac_means = jac_means};
    gs_parallel_range(nthreads, n, SUN_CHUNK, sun_fisher_range, &job);
}
#endif
