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
 * appearance.c's helpers (sh_rest_basis, sigmoidf, pow_pos, normalise3, dot3) are used as they
 * stand there: the file is included below, so the two cannot drift apart; its three exported entry
 * points are renamed and hidden, the library exports them from appearance.c itself.
 */
/* the system headers first, so that only appearance.c's own definitions fall under `hidden` */
#include <math.h>
#include <stdint.h>
#include <string.h>
#ifdef _OPENMP
#include <omp.h>
#endif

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

/* Per model: n0 [n,3] = normals / max(|normals|, eps), alb [n,3] = sigmoid(albedo_logits),
 * ks [n] = sigmoid(spec_logits). */
void gs_infer_sun_prepare(int64_t n, const float *normals, const float *albedo_logits, const float *spec_logits,
                          float *n0, float *alb, float *ks, int nthreads) {
#pragma omp parallel for schedule(static) num_threads(gs_region_threads(nthreads))
    for (int64_t g = 0; g < n; ++g) {
        normalise3(normals + 3 * g, n0 + 3 * g);
        ks[g] = sigmoidf(spec_logits[g]);
        for (int c = 0; c < 3; ++c) alb[3 * g + c] = sigmoidf(albedo_logits[3 * g + c]);
    }
}

/* Per Sun context: vis [n] = sigmoid(sum_k sun_vis[g, k] vis_basis[k]), vis_basis [n_vis] the real
 * SH basis at the unit Sun direction. */
void gs_infer_sun_vis(int64_t n, const float *sun_vis, int n_vis, const float *vis_basis, float *vis, int nthreads) {
#pragma omp parallel for schedule(static) num_threads(gs_region_threads(nthreads))
    for (int64_t g = 0; g < n; ++g) {
        float zv = 0.0f;
        const float *w = sun_vis + (size_t)g * n_vis;
        for (int k = 0; k < n_vis; ++k) zv += w[k] * vis_basis[k];
        vis[g] = sigmoidf(zv);
    }
}

/* Channel k of Gaussian g in a layout of `channels` channels per Gaussian stored in slabs of
 * `slab` channels ([ceil(channels / slab)] x [n, width of the slab]): each slab is the colour
 * array of one compositing pass, so the passes need no copy. */
static inline size_t slab_index(int64_t n, int64_t g, int k, int channels, int slab) {
    const int p = k / slab, first = p * slab, width = channels - first < slab ? channels - first : slab;
    return (size_t)first * (size_t)n + (size_t)g * (size_t)width + (size_t)(k - first);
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
    const int na = (deg + 1) * (deg + 1) - 1;
#pragma omp parallel for schedule(static) num_threads(gs_region_threads(nthreads))
    for (int64_t g = 0; g < n; ++g) {
        /* the camera's terms: v, the residual, the normal turned towards the camera */
        const float *m = means + 3 * g, *ng = n0 + 3 * g;
        float d[3] = {cam[0] - m[0], cam[1] - m[1], cam[2] - m[2]}, v[3];
        normalise3(d, v);
        float b[MAX_REST], res[3] = {0.0f, 0.0f, 0.0f}, nv[3];
        sh_rest_basis(deg, v, b, NULL);
        const float *R = sh_rest + (size_t)g * n_rest_stored * 3;
        for (int k = 0; k < na; ++k)
            for (int c = 0; c < 3; ++c) res[c] += b[k] * R[3 * k + c];
        const int flip = dot3(ng, v) < 0.0f;
        for (int i = 0; i < 3; ++i) nv[i] = flip ? -ng[i] : ng[i];
        /* each Sun's */
        for (int j = 0; j < n_suns; ++j) {
            const float *s = suns + 3 * j;
            const float ndl_raw = dot3(nv, s), ndl = ndl_raw < 0.0f ? 0.0f : ndl_raw;
            const float hr[3] = {s[0] + v[0], s[1] + v[1], s[2] + v[2]};
            float h[3];
            normalise3(hr, h);
            const float nh_raw = dot3(nv, h), nh = nh_raw < 0.0f ? 0.0f : nh_raw;
            const float spec = ks[g] * pow_pos(nh, exponent), vj = vis[(size_t)j * n + g];
            for (int c = 0; c < 3; ++c) {
                const float x = vj * (alb[3 * g + c] * ndl + spec) + res[c];
                colors[slab_index(n, g, 3 * j + c, channels, slab)] = x < 0.0f ? 0.0f : x;
            }
        }
    }
}
