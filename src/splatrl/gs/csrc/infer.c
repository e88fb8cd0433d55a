/*
 * Forward-only "sun" colours for evaluation renders (splatrl/gs/infer.py): the colours of
 * appearance.c's gs_sun_colors_forward bit for bit, for one camera and several Sun directions at
 * once, without the state a backward would need.
 *
 * appearance.c evaluates, per Gaussian and render, every term of
 *
 *   color_c = max(0, vis(s) (sigmoid(albedo_c) max(0, n.s) + sigmoid(spec) max(0, n.h)^p) + res_c(v))
 *
 * (five expf, the view SH residual, three normalisations). Most of them depend on fewer things
 * than the render: sigmoid(albedo), sigmoid(spec) and the unit normal n0 on the model alone
 * (gs_infer_sun_prepare, once per model), vis on the Sun alone (gs_infer_sun_vis, once per Sun
 * context), the view direction v, the residual res and the camera-facing normal n on the camera
 * alone (once per view in gs_infer_sun_colors); only n.s, the half vector h and the specular power
 * depend on both. Each term is computed by the same operations in the same order as appearance.c's
 * sun_state (IEEE single precision, no contraction: -std=c11), so the colours are equal to the
 * last bit.
 *
 * appearance.c's 8-lane helpers (sh_rest_basis, vsigmoid, vpow_pos, normalise3, dot3) are used as
 * they stand there, one Gaussian in every lane: the file is included below, so the two cannot drift
 * apart; its three exported entry points are renamed and hidden, the library exports them from
 * appearance.c itself. The work runs on the library's thread pool (threads.h) in chunks of
 * Gaussians, each Gaussian's arithmetic independent of the chunk and thread.
 */
/* the system headers first, so that only appearance.c's own definitions fall under `hidden` */
#include <math.h>
#include <stdint.h>
#include <string.h>

#define gs_sun_state_floats gs_infer_unused_sun_state_floats
#define gs_sun_colors_forward gs_infer_unused_sun_colors_forward
#define gs_sun_colors_backward gs_infer_unused_sun_colors_backward
#pragma GCC visibility push(hidden)
#include "appearance.c"
#pragma GCC visibility pop
#undef gs_sun_state_floats
#undef gs_sun_colors_forward
#undef gs_sun_colors_backward

#include "threads.h"

/* appearance.c's helpers work on 8 Gaussians a lane each; here each Gaussian is one lane (its value
 * in every lane, lane 0 read back), so every value is the same operations on the same floats. */
static inline float sigmoid1(float x) { return vsigmoid(vsplat(x))[0]; }
static inline void normalise1(const float *x, float *u) {
    const v8f xv[3] = {vsplat(x[0]), vsplat(x[1]), vsplat(x[2])};
    v8f uv[3];
    normalise3(xv, uv);
    for (int i = 0; i < 3; ++i) u[i] = uv[i][0];
}
static inline float dot1(const float *a, const float *b) {
    const v8f av[3] = {vsplat(a[0]), vsplat(a[1]), vsplat(a[2])}, bv[3] = {vsplat(b[0]), vsplat(b[1]), vsplat(b[2])};
    return dot3(av, bv)[0];
}

#define INFER_CHUNK 256 /* Gaussians per work item of the thread pool */

typedef struct {
    const float *normals, *albedo_logits, *spec_logits, *sun_vis, *vis_basis;
    float *n0, *alb, *ks, *vis;
    int n_vis;
} PrepareJob;

static void prepare_range(void *ctx, int64_t begin, int64_t end) {
    const PrepareJob *j = (const PrepareJob *)ctx;
    for (int64_t g = begin; g < end; ++g) {
        normalise1(j->normals + 3 * g, j->n0 + 3 * g);
        j->ks[g] = sigmoid1(j->spec_logits[g]);
        for (int c = 0; c < 3; ++c) j->alb[3 * g + c] = sigmoid1(j->albedo_logits[3 * g + c]);
    }
}

/* Per model: n0 [n,3] = normals / max(|normals|, eps), alb [n,3] = sigmoid(albedo_logits),
 * ks [n] = sigmoid(spec_logits). */
void gs_infer_sun_prepare(int64_t n, const float *normals, const float *albedo_logits, const float *spec_logits,
                          float *n0, float *alb, float *ks, int nthreads) {
    PrepareJob job = {.normals = normals, .albedo_logits = albedo_logits, .spec_logits = spec_logits,
                      .n0 = n0, .alb = alb, .ks = ks};
    gs_parallel_range(nthreads, n, INFER_CHUNK, prepare_range, &job);
}

static void vis_range(void *ctx, int64_t begin, int64_t end) {
    const PrepareJob *j = (const PrepareJob *)ctx;
    for (int64_t g = begin; g < end; ++g) {
        float zv = 0.0f;
        const float *w = j->sun_vis + (size_t)g * j->n_vis;
        for (int k = 0; k < j->n_vis; ++k) zv += w[k] * j->vis_basis[k];
        j->vis[g] = sigmoid1(zv);
    }
}

/* Per Sun context: vis [n] = sigmoid(sum_k sun_vis[g, k] vis_basis[k]), vis_basis [n_vis] the real
 * SH basis at the unit Sun direction. */
void gs_infer_sun_vis(int64_t n, const float *sun_vis, int n_vis, const float *vis_basis, float *vis, int nthreads) {
    PrepareJob job = {.sun_vis = sun_vis, .vis_basis = vis_basis, .vis = vis, .n_vis = n_vis};
    gs_parallel_range(nthreads, n, INFER_CHUNK, vis_range, &job);
}

/* Channel k of Gaussian g in a layout of `channels` channels per Gaussian stored in slabs of
 * `slab` channels ([ceil(channels / slab)] x [n, width of the slab]): each slab is the colour
 * array of one compositing pass, so the passes need no copy. */
static inline size_t slab_index(int64_t n, int64_t g, int k, int channels, int slab) {
    const int p = k / slab, first = p * slab, width = channels - first < slab ? channels - first : slab;
    return (size_t)first * (size_t)n + (size_t)g * (size_t)width + (size_t)(k - first);
}

typedef struct {
    int64_t n;
    int n_suns, n_rest_stored, deg, channels, slab;
    const float *means, *n0, *alb, *ks, *vis, *sh_rest, *cam, *suns;
    float exponent, *colors;
} ColorJob;

static void colors_range(void *ctx, int64_t begin, int64_t end) {
    const ColorJob *j = (const ColorJob *)ctx;
    const int na = (j->deg + 1) * (j->deg + 1) - 1;
    const int64_t n = j->n;
    for (int64_t g = begin; g < end; ++g) {
        /* the camera's terms: v, the residual, the normal turned towards the camera */
        const float *m = j->means + 3 * g, *ng = j->n0 + 3 * g;
        float d[3] = {j->cam[0] - m[0], j->cam[1] - m[1], j->cam[2] - m[2]}, v[3];
        normalise1(d, v);
        const v8f vv[3] = {vsplat(v[0]), vsplat(v[1]), vsplat(v[2])};
        v8f bv[MAX_REST];
        sh_rest_basis(j->deg, vv, bv, NULL);
        float res[3] = {0.0f, 0.0f, 0.0f}, nv[3];
        const float *R = j->sh_rest + (size_t)g * j->n_rest_stored * 3;
        for (int k = 0; k < na; ++k)
            for (int c = 0; c < 3; ++c) res[c] += bv[k][0] * R[3 * k + c];
        const int flip = dot1(ng, v) < 0.0f;
        for (int i = 0; i < 3; ++i) nv[i] = flip ? -ng[i] : ng[i];
        /* each Sun's */
        for (int s_i = 0; s_i < j->n_suns; ++s_i) {
            const float *s = j->suns + 3 * s_i;
            const float ndl_raw = dot1(nv, s), ndl = ndl_raw < 0.0f ? 0.0f : ndl_raw;
            const float hr[3] = {s[0] + v[0], s[1] + v[1], s[2] + v[2]};
            float h[3];
            normalise1(hr, h);
            const float nh_raw = dot1(nv, h), nh = nh_raw < 0.0f ? 0.0f : nh_raw;
            const float spec = j->ks[g] * vpow_pos(vsplat(nh), j->exponent)[0], vj = j->vis[(size_t)s_i * n + g];
            for (int c = 0; c < 3; ++c) {
                const float x = vj * (j->alb[3 * g + c] * ndl + spec) + res[c];
                j->colors[slab_index(n, g, 3 * s_i + c, j->channels, j->slab)] = x < 0.0f ? 0.0f : x;
            }
        }
    }
}

/* Colours of n_suns Sun directions for one camera: sun j in channels 3j..3j+2 of `colors`, laid out
 * as slab_index gives with `channels` (>= 3 n_suns) channels in slabs of `slab`.
 * means [n,3]; n0, alb [n,3] and ks [n] from gs_infer_sun_prepare; vis [n_suns, n] from
 * gs_infer_sun_vis; sh_rest [n, n_rest_stored, 3] of which the first (deg+1)^2-1 rows are used;
 * cam [3] camera centre (m); suns [n_suns, 3] unit Sun directions (none zero: eclipse is black). */
void gs_infer_sun_colors(int64_t n, int n_suns, const float *means, const float *n0, const float *alb,
                         const float *ks, const float *vis, const float *sh_rest, int n_rest_stored, int deg,
                         const float *cam, const float *suns, float exponent, float *colors, int channels, int slab,
                         int nthreads) {
    ColorJob job = {.n = n, .n_suns = n_suns, .n_rest_stored = n_rest_stored, .deg = deg, .channels = channels,
                    .slab = slab, .means = means, .n0 = n0, .alb = alb, .ks = ks, .vis = vis, .sh_rest = sh_rest,
                    .cam = cam, .suns = suns, .exponent = exponent, .colors = colors};
    gs_parallel_range(nthreads, n, INFER_CHUNK, colors_range, &job);
}
