/*
 * The Sun-conditioned appearance of splatrl/gs/model.py (GaussianModel.colors, "sun" mode),
 * forward and hand-written backward in one pass per Gaussian, parallel over chunks of Gaussians (threads.h). Loaded
 * through ctypes with the rasterizer (same library); the PyTorch version in model.py is the
 * reference the tests compare against. Per Gaussian, with s the unit Sun direction:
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

/* Basis B_1.. B_{(deg+1)^2-1} at unit v into b[], and if db != NULL its gradient as a polynomial
 * of (x, y, z) into db[k][3] (the radial part is removed later by v's normalisation). */
static void sh_rest_basis(int deg, const float *v, float *b, float (*db)[3]) {
    const float x = v[0], y = v[1], z = v[2];
    if (deg < 1) return;
    b[0] = -C1 * y, b[1] = C1 * z, b[2] = -C1 * x;
    if (db) {
        db[0][0] = 0, db[0][1] = -C1, db[0][2] = 0;
        db[1][0] = 0, db[1][1] = 0, db[1][2] = C1;
        db[2][0] = -C1, db[2][1] = 0, db[2][2] = 0;
    }
    if (deg < 2) return;
    const float xx = x * x, yy = y * y, zz = z * z, xy = x * y, yz = y * z, xz = x * z;
    b[3] = C2[0] * xy;
    b[4] = C2[1] * yz;
    b[5] = C2[2] * (2.0f * zz - xx - yy);
    b[6] = C2[3] * xz;
    b[7] = C2[4] * (xx - yy);
    if (db) {
        db[3][0] = C2[0] * y, db[3][1] = C2[0] * x, db[3][2] = 0;
        db[4][0] = 0, db[4][1] = C2[1] * z, db[4][2] = C2[1] * y;
        db[5][0] = -2.0f * C2[2] * x, db[5][1] = -2.0f * C2[2] * y, db[5][2] = 4.0f * C2[2] * z;
        db[6][0] = C2[3] * z, db[6][1] = 0, db[6][2] = C2[3] * x;
        db[7][0] = 2.0f * C2[4] * x, db[7][1] = -2.0f * C2[4] * y, db[7][2] = 0;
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
        db[8][0] = 6.0f * C3[0] * xy, db[8][1] = 3.0f * C3[0] * (xx - yy), db[8][2] = 0;
        db[9][0] = C3[1] * yz, db[9][1] = C3[1] * xz, db[9][2] = C3[1] * xy;
        db[10][0] = -2.0f * C3[2] * xy, db[10][1] = C3[2] * (4.0f * zz - xx - 3.0f * yy), db[10][2] = 8.0f * C3[2] * yz;
        db[11][0] = -6.0f * C3[3] * xz, db[11][1] = -6.0f * C3[3] * yz, db[11][2] = 3.0f * C3[3] * (2.0f * zz - xx - yy);
        db[12][0] = C3[4] * (4.0f * zz - 3.0f * xx - yy), db[12][1] = -2.0f * C3[4] * xy, db[12][2] = 8.0f * C3[4] * xz;
        db[13][0] = 2.0f * C3[5] * xz, db[13][1] = -2.0f * C3[5] * yz, db[13][2] = C3[5] * (xx - yy);
        db[14][0] = 3.0f * C3[6] * (xx - yy), db[14][1] = -6.0f * C3[6] * xy, db[14][2] = 0;
    }
}

static inline float sigmoidf(float x) { return 1.0f / (1.0f + expf(-x)); }

/* x^p for x >= 0: by repeated squaring when p is a whole number up to 64 (the default 32 takes five
 * multiplications instead of a powf, to a few ulp of it), else powf. */
static inline float pow_pos(float x, float p) {
    if (p >= 0.0f && p <= 64.0f && p == (float)(int)p) {
        float r = 1.0f, b = x;
        for (int e = (int)p; e > 0; e >>= 1, b *= b)
            if (e & 1) r *= b;
        return r;
    }
    return powf(x, p);
}
static inline float dot3(const float *a, const float *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

/* x / max(|x|, eps) into u; returns |x|. */
static inline float normalise3(const float *x, float *u) {
    const float len = sqrtf(dot3(x, x)), den = len < NORM_EPS ? NORM_EPS : len;
    for (int i = 0; i < 3; ++i) u[i] = x[i] / den;
    return len;
}

/* Gradient w.r.t. x of u = x / max(|x|, eps) given g = dL/du (len = |x|), into gx. */
static inline void normalise3_backward(const float *u, float len, const float *g, float *gx) {
    if (len < NORM_EPS) {
        for (int i = 0; i < 3; ++i) gx[i] = g[i] / NORM_EPS;
        return;
    }
    const float ug = dot3(u, g);
    for (int i = 0; i < 3; ++i) gx[i] = (g[i] - u[i] * ug) / len;
}

typedef struct {
    const float *means, *normals, *albedo_logits, *spec_logits, *sun_vis, *vis_basis, *sh_rest;
    const float *cam, *sun;
    int n_vis, n_rest_stored, deg;
    float exponent;
} SunInputs;

/* Per-Gaussian forward values the backward needs again. */
typedef struct {
    float v[3], view_len, n0[3], nrm_len, h[3], hr_len, ndl_raw, nh_raw, nh, pw, ks, vis, alb[3], x[3];
    int flip;
} SunState;

static void sun_state(const SunInputs *in, int64_t g, SunState *st) {
    const float *m = in->means + 3 * g, *s = in->sun;
    float d[3] = {in->cam[0] - m[0], in->cam[1] - m[1], in->cam[2] - m[2]};
    st->view_len = normalise3(d, st->v);
    const int na = (in->deg + 1) * (in->deg + 1) - 1;
    float b[MAX_REST], res[3] = {0.0f, 0.0f, 0.0f}, n[3];
    sh_rest_basis(in->deg, st->v, b, NULL);
    const float *R = in->sh_rest + (size_t)g * in->n_rest_stored * 3;
    for (int k = 0; k < na; ++k)
        for (int c = 0; c < 3; ++c) res[c] += b[k] * R[3 * k + c];
    st->nrm_len = normalise3(in->normals + 3 * g, st->n0);
    st->flip = dot3(st->n0, st->v) < 0.0f;
    for (int i = 0; i < 3; ++i) n[i] = st->flip ? -st->n0[i] : st->n0[i];
    st->ndl_raw = dot3(n, s);
    const float ndl = st->ndl_raw < 0.0f ? 0.0f : st->ndl_raw;
    const float hr[3] = {s[0] + st->v[0], s[1] + st->v[1], s[2] + st->v[2]};
    st->hr_len = normalise3(hr, st->h);
    st->nh_raw = dot3(n, st->h);
    st->nh = st->nh_raw < 0.0f ? 0.0f : st->nh_raw;
    st->ks = sigmoidf(in->spec_logits[g]);
    st->pw = pow_pos(st->nh, in->exponent);
    const float spec = st->ks * st->pw;
    float zv = 0.0f;
    const float *w = in->sun_vis + (size_t)g * in->n_vis;
    for (int k = 0; k < in->n_vis; ++k) zv += w[k] * in->vis_basis[k];
    st->vis = sigmoidf(zv);
    for (int c = 0; c < 3; ++c) {
        st->alb[c] = sigmoidf(in->albedo_logits[3 * g + c]);
        st->x[c] = st->vis * (st->alb[c] * ndl + spec) + res[c];
    }
}

int gs_sun_state_floats(void) { return (int)(sizeof(SunState) / sizeof(float)); }

#define SUN_CHUNK 256 /* Gaussians per work item */

/* One call's arguments (forward or backward), for its work items. */
typedef struct {
    SunInputs in;
    float *colors;
    SunState *state;
    const float *g_colors;
    float *g_means, *g_normals, *g_albedo_logits, *g_spec_logits, *g_sun_vis, *g_sh_rest;
} SunJob;

static void sun_forward_range(void *ctx, int64_t begin, int64_t end) {
    const SunJob *job = (const SunJob *)ctx;
    for (int64_t g = begin; g < end; ++g) {
        SunState *st = job->state + g;
        sun_state(&job->in, g, st);
        for (int c = 0; c < 3; ++c) job->colors[3 * g + c] = st->x[c] < 0.0f ? 0.0f : st->x[c];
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
                  .colors = colors, .state = (SunState *)state};
    gs_parallel_range(nthreads, n, SUN_CHUNK, sun_forward_range, &job);
}

static void sun_backward_range(void *ctx, int64_t begin, int64_t end) {
    const SunJob *job = (const SunJob *)ctx;
    const int n_vis = job->in.n_vis, n_rest_stored = job->in.n_rest_stored, deg = job->in.deg;
    const float *vis_basis = job->in.vis_basis, *sh_rest = job->in.sh_rest, *sun = job->in.sun, exponent = job->in.exponent;
    const float *g_colors = job->g_colors;
    float *g_means = job->g_means, *g_normals = job->g_normals, *g_albedo_logits = job->g_albedo_logits,
          *g_spec_logits = job->g_spec_logits, *g_sun_vis = job->g_sun_vis, *g_sh_rest = job->g_sh_rest;
    const int na = (deg + 1) * (deg + 1) - 1;
    const SunState *states = job->state;
    for (int64_t g = begin; g < end; ++g) {
        const SunState *st = states + g;
        const float *s = sun, *R = sh_rest + (size_t)g * n_rest_stored * 3;
        float gx[3];
        for (int c = 0; c < 3; ++c) gx[c] = st->x[c] >= 0.0f ? g_colors[3 * g + c] : 0.0f;
        /* view-dependent residual */
        float *gR = g_sh_rest + (size_t)g * n_rest_stored * 3, gv[3] = {0.0f, 0.0f, 0.0f};
        if (na > 0) {
            float b[MAX_REST], db[MAX_REST][3];
            sh_rest_basis(deg, st->v, b, db);
            for (int k = 0; k < na; ++k) {
                float gb = 0.0f;
                for (int c = 0; c < 3; ++c) {
                    gR[3 * k + c] = b[k] * gx[c];
                    gb += R[3 * k + c] * gx[c];
                }
                for (int i = 0; i < 3; ++i) gv[i] += gb * db[k][i];
            }
        }
        memset(gR + 3 * na, 0, sizeof(float) * (size_t)(n_rest_stored - na) * 3);
        /* lit = vis (albedo ndl + spec) */
        const float ndl = st->ndl_raw < 0.0f ? 0.0f : st->ndl_raw, spec = st->ks * st->pw;
        float g_vis = 0.0f, g_ndl = 0.0f, g_spec = 0.0f;
        for (int c = 0; c < 3; ++c) {
            g_vis += gx[c] * (st->alb[c] * ndl + spec);
            g_ndl += gx[c] * st->alb[c];
            g_spec += gx[c];
            g_albedo_logits[3 * g + c] = gx[c] * st->vis * ndl * st->alb[c] * (1.0f - st->alb[c]);
        }
        g_ndl *= st->vis, g_spec *= st->vis;
        const float g_z = g_vis * st->vis * (1.0f - st->vis);
        for (int k = 0; k < n_vis; ++k) g_sun_vis[(size_t)g * n_vis + k] = g_z * vis_basis[k];
        g_spec_logits[g] = g_spec * st->pw * st->ks * (1.0f - st->ks);
        const float g_nh =
            st->nh_raw >= 0.0f ? g_spec * st->ks * exponent * pow_pos(st->nh, exponent - 1.0f) : 0.0f;
        const float g_ndl_raw = st->ndl_raw >= 0.0f ? g_ndl : 0.0f;
        /* n.h and n.s with n = ±n0; h = normalise(s + v) */
        const float sign = st->flip ? -1.0f : 1.0f;
        float g_n0[3], g_h[3], g_hr[3];
        for (int i = 0; i < 3; ++i) {
            g_n0[i] = sign * (g_nh * st->h[i] + g_ndl_raw * s[i]);
            g_h[i] = g_nh * sign * st->n0[i];
        }
        normalise3_backward(st->h, st->hr_len, g_h, g_hr);
        for (int i = 0; i < 3; ++i) gv[i] += g_hr[i];
        normalise3_backward(st->n0, st->nrm_len, g_n0, g_normals + 3 * g);
        float gd[3];
        normalise3_backward(st->v, st->view_len, gv, gd);
        for (int i = 0; i < 3; ++i) g_means[3 * g + i] = -gd[i];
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
                  .state = (SunState *)state, .g_colors = g_colors, .g_means = g_means, .g_normals = g_normals,
                  .g_albedo_logits = g_albedo_logits, .g_spec_logits = g_spec_logits, .g_sun_vis = g_sun_vis,
                  .g_sh_rest = g_sh_rest};
    gs_parallel_range(nthreads, n, SUN_CHUNK, sun_backward_range, &job);
}
