/*
 * sMDP PPO's arithmetic for SB3's MlpPolicy in C (``ppo.implementation: c``): the policy's forward
 * (the rollout's step) and the whole minibatch update (loss, gradient, global-norm clip, Adam) of
 * splatrl/rl/fused.py, one call each, on the flat float32 parameter vector of fused.FlatParams.
 *
 * The algorithm is fused.py's, line for line (see its docstring for the formulas); what differs is
 * rounding. The matrix products are this file's own (gemm below: every output element summed over
 * k in order), tanh and exp are this file's own polynomials (vtanh, exp2_poly: a few ulp), and the
 * vectors are GCC/Clang vector extensions compiled without contraction into FMAs (-std=c11; the
 * products' multiply-adds are explicit FMA3 instructions, exactly rounded), so a result depends on
 * this source and the IEEE operations it names only: the same bytes on any
 * x86-64 CPU with AVX2, whatever BLAS or libm the machine has. Everything runs on the calling
 * thread (the products are a few MFLOP per minibatch).
 *
 * The spec (int32) describes the network inside the flat vector ``theta`` (offsets in floats):
 *   [0] D  observation features      [1] A  action dimensions
 *   [2] H1 rows of the stacked first layers (actor's then critic's)   [3] W  the actor's share of them
 *   [4] n_pi, [5] n_vf  further tanh layers of each network
 *   [6] first-layers weight [H1, D], [7] their bias [H1]
 *   then per further layer of the actor, then of the critic: in, out, weight [out, in], bias [out]
 *   then action head weight [A, Hpi], bias [A]; value head weight [1, Hvf], bias [1]; log_std [A].
 * A second vector ``wt`` of theta's size holds each weight transposed ([in, out]) at the weight's
 * own offset: the forward's products read it (ppo_transpose writes it).
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "../../gs/csrc/simd.h"

#define MAX_LAYERS 16

/* acc + x y as one fused multiply-add (exactly rounded: the same bits on every CPU with FMA3; the
 * build's flags require it on x86-64); elsewhere a multiply and an add. */
static inline v8f vfma(v8f x, v8f y, v8f acc) {
#ifdef __FMA__
    return __builtin_ia32_vfmaddps256(x, y, acc);
#else
    return acc + x * y;
#endif
}

typedef struct {
    int in, out;
    int64_t w, b;
} Layer;

typedef struct {
    int D, A, H1, W, n_pi, n_vf;
    int64_t w1, b1;
    Layer pi[MAX_LAYERS], vf[MAX_LAYERS];
    int64_t wa, ba, wv, bv, log_std;
} Spec;

/* 0 on success, -1 for a spec this file cannot hold */
static int read_spec(const int32_t *s, Spec *p) {
    p->D = s[0], p->A = s[1], p->H1 = s[2], p->W = s[3], p->n_pi = s[4], p->n_vf = s[5];
    if (p->n_pi < 0 || p->n_pi > MAX_LAYERS || p->n_vf < 0 || p->n_vf > MAX_LAYERS) return -1;
    p->w1 = s[6], p->b1 = s[7];
    int i = 8;
    for (int k = 0; k < p->n_pi; ++k, i += 4) p->pi[k] = (Layer){s[i], s[i + 1], s[i + 2], s[i + 3]};
    for (int k = 0; k < p->n_vf; ++k, i += 4) p->vf[k] = (Layer){s[i], s[i + 1], s[i + 2], s[i + 3]};
    p->wa = s[i], p->ba = s[i + 1], p->wv = s[i + 2], p->bv = s[i + 3], p->log_std = s[i + 4];
    return 0;
}

/* The widest of the observation and every layer's output: the backward's gradient rows (the
 * workspace's size and its layout in ppo_loss_grad both read it). */
static int widest_width(const Spec *p) {
    int w = p->H1 > p->D ? p->H1 : p->D;
    for (int k = 0; k < p->n_pi; ++k) w = p->pi[k].out > w ? p->pi[k].out : w;
    for (int k = 0; k < p->n_vf; ++k) w = p->vf[k].out > w ? p->vf[k].out : w;
    return w;
}
static int pi_width(const Spec *p) { return p->n_pi ? p->pi[p->n_pi - 1].out : p->W; }
static int vf_width(const Spec *p) { return p->n_vf ? p->vf[p->n_vf - 1].out : p->H1 - p->W; }

/* ------------------------------------------------------------------------------------------- */
/* C[m, n] (row stride ldc) = sum over k = 0..K-1, in order, of A(m, k) B[k, n], where
 * A(m, k) = a[m * sam + k * sak] and B is row-major with row stride ldb. Blocks of 6 rows by 16
 * columns in registers (12 accumulators); the edges (rows past the last whole block of 6, columns
 * past the last whole 16) take the same sums in the same order through masked loads and stores. */
static void transpose_into(const float *w, int rows, int cols, float *wt);

static inline v8f vld(const float *p) {
    v8f v;
    __builtin_memcpy(&v, p, sizeof v);
    return v;
}
static inline void vst(float *p, v8f v) { __builtin_memcpy(p, &v, sizeof v); }

#define MR 6
static void block_6x16(int K, const float *a, int64_t sam, int64_t sak, const float *b, int64_t ldb, float *c,
                       int64_t ldc) {
    v8f c00 = vsplat(0.0f), c01 = c00, c10 = c00, c11 = c00, c20 = c00, c21 = c00;
    v8f c30 = c00, c31 = c00, c40 = c00, c41 = c00, c50 = c00, c51 = c00;
    const float *a0 = a, *a1 = a + sam, *a2 = a + 2 * sam, *a3 = a + 3 * sam, *a4 = a + 4 * sam, *a5 = a + 5 * sam;
    for (int64_t k = 0; k < K; ++k) {
        const v8f b0 = vld(b + k * ldb), b1 = vld(b + k * ldb + V8);
        const int64_t o = k * sak;
        v8f x = vsplat(a0[o]);
        c00 = vfma(x, b0, c00), c01 = vfma(x, b1, c01);
        x = vsplat(a1[o]);
        c10 = vfma(x, b0, c10), c11 = vfma(x, b1, c11);
        x = vsplat(a2[o]);
        c20 = vfma(x, b0, c20), c21 = vfma(x, b1, c21);
        x = vsplat(a3[o]);
        c30 = vfma(x, b0, c30), c31 = vfma(x, b1, c31);
        x = vsplat(a4[o]);
        c40 = vfma(x, b0, c40), c41 = vfma(x, b1, c41);
        x = vsplat(a5[o]);
        c50 = vfma(x, b0, c50), c51 = vfma(x, b1, c51);
    }
    vst(c, c00), vst(c + V8, c01), c += ldc;
    vst(c, c10), vst(c + V8, c11), c += ldc;
    vst(c, c20), vst(c + V8, c21), c += ldc;
    vst(c, c30), vst(c + V8, c31), c += ldc;
    vst(c, c40), vst(c + V8, c41), c += ldc;
    vst(c, c50), vst(c + V8, c51);
}

/* The edges: `rows` (1..6) rows by nn (1..16) columns, B read through masked loads once per k and
 * shared by the rows (a row past `rows` repeats the last and is not stored). */
static void block_edge(int rows, int nn, int K, const float *a, int64_t sam, int64_t sak, const float *b, int64_t ldb,
                       float *c, int64_t ldc) {
    const int m0 = nn < V8 ? nn : V8, m1 = nn - V8;
    const float *ar[MR];
    for (int r = 0; r < MR; ++r) ar[r] = a + (r < rows ? r : rows - 1) * sam;
    v8f acc[MR][2];
    for (int r = 0; r < MR; ++r) acc[r][0] = acc[r][1] = vsplat(0.0f);
    for (int64_t k = 0; k < K; ++k) {
        const v8f b0 = vload_masked(b + k * ldb, m0), b1 = m1 > 0 ? vload_masked(b + k * ldb + V8, m1) : vsplat(0.0f);
        const int64_t o = k * sak;
        for (int r = 0; r < MR; ++r) {
            const v8f x = vsplat(ar[r][o]);
            acc[r][0] = vfma(x, b0, acc[r][0]);
            acc[r][1] = vfma(x, b1, acc[r][1]);
        }
    }
    for (int r = 0; r < rows; ++r) {
        vstore_masked(c + r * ldc, m0, acc[r][0]);
        if (m1 > 0) vstore_masked(c + r * ldc + V8, m1, acc[r][1]);
    }
}

static void gemm(int M, int N, int K, const float *a, int64_t sam, int64_t sak, const float *b, int64_t ldb,
                 float *c, int64_t ldc) {
    for (int n0 = 0; n0 < N; n0 += 2 * V8) {
        const int nn = N - n0 < 2 * V8 ? N - n0 : 2 * V8;
        for (int m = 0; m < M; m += MR) {
            const int rows = M - m < MR ? M - m : MR;
            if (rows == MR && nn == 2 * V8) block_6x16(K, a + m * sam, sam, sak, b + n0, ldb, c + m * ldc + n0, ldc);
            else block_edge(rows, nn, K, a + m * sam, sam, sak, b + n0, ldb, c + m * ldc + n0, ldc);
        }
    }
}

/* ------------------------------------------------------------------------------------------- */
/* 2^f for f in [-0.5, 0.5]: degree-6 least-squares polynomial on Chebyshev nodes, Horner's rule in
 * FMAs (relative error about 1e-7 in float32). */
static inline v8f exp2_poly(v8f f) {
    v8f p = vfma(vsplat(1.5469732e-4f), f, vsplat(1.3400433e-3f));
    p = vfma(p, f, vsplat(9.618025e-3f));
    p = vfma(p, f, vsplat(5.550327e-2f));
    p = vfma(p, f, vsplat(2.402265e-1f));
    p = vfma(p, f, vsplat(6.931472e-1f));
    return vfma(p, f, vsplat(1.0f));
}

/* tanh, lane by lane. |x| < 0.625: x + x z P(z) with z = x^2 (P: degree-4 least-squares fit of
 * (tanh(x)/x - 1)/z, 1.5 ulp); otherwise (1 - e) / (1 + e) with e = exp(-2|x|) = 2^y, y rounded to
 * n + f (f in [-0.5, 0.5]) and 2^n put into the exponent; |x| > 9 gives +-1 (e < 2^-25). */
static inline v8f vtanh(v8f x) {
    const v8i sign = (v8i)x & vsplati((int32_t)0x80000000);
    v8f ax = (v8f)((v8i)x & vsplati(0x7fffffff));
    ax = vsel(ax > vsplat(9.0f), vsplat(9.0f), ax);
    const v8f z = x * x;
    v8f p = vfma(vsplat(-6.1543435e-3f), z, vsplat(2.104495e-2f));
    p = vfma(p, z, vsplat(-5.3863708e-2f));
    p = vfma(p, z, vsplat(1.3332888e-1f));
    p = vfma(p, z, vsplat(-3.333333e-1f));
    const v8f small = vfma(x * z, p, x);
    const v8f y = ax * -2.88539008f; /* -2 log2(e) |x|, in [-26, 0] */
    const v8f magic = vsplat(12582912.0f); /* 1.5 * 2^23: adding it rounds to the nearest integer */
    const v8f t = y + magic;
    const v8i n = (v8i)t - (v8i)magic;
    const v8f e = (v8f)((v8i)exp2_poly(y - (t - magic)) + (n << 23));
    const v8f large = (v8f)((v8i)((1.0f - e) / (1.0f + e)) | sign);
    return vsel(ax < vsplat(0.625f), (v8f)((v8i)small | sign), large); /* the sign of -0 kept */
}

/* Rows of C [M, N] (stride ldc): C += bias, then tanh when act (whole vectors, then a masked tail). */
static void bias_act(int M, int N, float *c, int64_t ldc, const float *bias, int act) {
    const int full = N - N % V8;
    for (int m = 0; m < M; ++m) {
        float *row = c + m * ldc;
        int n = 0;
        for (; n < full; n += V8) {
            const v8f v = vld(row + n) + vld(bias + n);
            vst(row + n, act ? vtanh(v) : v);
        }
        if (n < N) {
            const v8f v = vload_masked(row + n, N - n) + vload_masked(bias + n, N - n);
            vstore_masked(row + n, N - n, act ? vtanh(v) : v);
        }
    }
}

/* out [M, N] = act(x [M, K] (row stride ldx) @ W^T + b), W^T read from wt ([K, N]) */
static void dense(int M, int N, int K, const float *x, int64_t ldx, const float *wt, const float *bias, float *out,
                  int64_t ldo, int act) {
    gemm(M, N, K, x, ldx, 1, wt, N, out, ldo);
    bias_act(M, N, out, ldo, bias, act);
}

/* Floats of workspace the forward needs for a batch of B (the layers' outputs). */
static int64_t forward_floats(const Spec *p, int B) {
    int64_t n = (int64_t)B * p->H1;
    for (int k = 0; k < p->n_pi; ++k) n += (int64_t)B * p->pi[k].out;
    for (int k = 0; k < p->n_vf; ++k) n += (int64_t)B * p->vf[k].out;
    return n;
}

/* The forward into ws: the first layers' output [B, H1], then each further layer's output. mean
 * [B, A], value [B]. acts_pi / acts_vf (n + 1 entries) get each network's layer outputs, the first
 * its part of the first layers' output (row stride in lds_*). */
static void forward(const Spec *p, const float *theta, const float *wt, int B, const float *x, float *ws, float *mean,
                    float *value, const float **acts_pi, int64_t *lds_pi, const float **acts_vf, int64_t *lds_vf) {
    float *h1 = ws;
    dense(B, p->H1, p->D, x, p->D, wt + p->w1, theta + p->b1, h1, p->H1, 1);
    ws += (int64_t)B * p->H1;
    acts_pi[0] = h1, lds_pi[0] = p->H1;
    acts_vf[0] = h1 + p->W, lds_vf[0] = p->H1;
    for (int net = 0; net < 2; ++net) {
        const Layer *ls = net ? p->vf : p->pi;
        const float **acts = net ? acts_vf : acts_pi;
        int64_t *lds = net ? lds_vf : lds_pi;
        for (int k = 0; k < (net ? p->n_vf : p->n_pi); ++k) {
            dense(B, ls[k].out, ls[k].in, acts[k], lds[k], wt + ls[k].w, theta + ls[k].b, ws, ls[k].out, 1);
            acts[k + 1] = ws, lds[k + 1] = ls[k].out;
            ws += (int64_t)B * ls[k].out;
        }
    }
    const int npi = p->n_pi, nvf = p->n_vf;
    dense(B, p->A, pi_width(p), acts_pi[npi], lds_pi[npi], wt + p->wa, theta + p->ba, mean, p->A, 0);
    dense(B, 1, vf_width(p), acts_vf[nvf], lds_vf[nvf], wt + p->wv, theta + p->bv, value, 1, 0);
}

/* wt [cols, rows] <- w [rows, cols]^T, by 8 x 8 blocks (masked at the edges). */
static void transpose_into(const float *w, int rows, int cols, float *wt) {
    for (int r0 = 0; r0 < rows; r0 += V8) {
        const int nr = rows - r0 < V8 ? rows - r0 : V8;
        for (int c0 = 0; c0 < cols; c0 += V8) {
            const int nc = cols - c0 < V8 ? cols - c0 : V8;
            v8f t[V8];
            for (int i = 0; i < V8; ++i) t[i] = i < nr ? vload_masked(w + (int64_t)(r0 + i) * cols + c0, nc) : vsplat(0.0f);
            vtranspose8(t);
            for (int j = 0; j < nc; ++j) vstore_masked(wt + (int64_t)(c0 + j) * rows + r0, nr, t[j]);
        }
    }
}

/* wt <- every weight of theta transposed, at its own offset. */
int ppo_transpose(const int32_t *spec, const float *theta, float *wt) {
    Spec p;
    if (read_spec(spec, &p)) return -1;
    transpose_into(theta + p.w1, p.H1, p.D, wt + p.w1);
    for (int k = 0; k < p.n_pi; ++k) transpose_into(theta + p.pi[k].w, p.pi[k].out, p.pi[k].in, wt + p.pi[k].w);
    for (int k = 0; k < p.n_vf; ++k) transpose_into(theta + p.vf[k].w, p.vf[k].out, p.vf[k].in, wt + p.vf[k].w);
    transpose_into(theta + p.wa, p.A, pi_width(&p), wt + p.wa);
    transpose_into(theta + p.wv, 1, vf_width(&p), wt + p.wv);
    return 0;
}

/* Floats of workspace ppo_forward and ppo_loss_grad need for a batch of B. */
int64_t ppo_workspace_floats(const int32_t *spec, int B) {
    Spec p;
    if (read_spec(spec, &p)) return -1;
    const int widest = widest_width(&p);
    /* forward's layer outputs; mean, value; then the backward's: two gradient rows of the widest
     * layer, the first layers' gradient [B, H1], per-row vectors (d_logp, d_values, ...) */
    return forward_floats(&p, B) + (int64_t)B * (p.A + 1) + 2 * (int64_t)B * widest + (int64_t)B * p.H1 +
           (int64_t)B * (2 * p.A + 8) + 64;
}

/* The policy's forward on x [B, D]: mean [B, A] and value [B] (wt: ppo_transpose's). */
int ppo_forward(const int32_t *spec, const float *theta, const float *wt, int B, const float *x, float *ws,
                float *mean, float *value) {
    Spec p;
    if (read_spec(spec, &p)) return -1;
    const float *acts_pi[MAX_LAYERS + 1], *acts_vf[MAX_LAYERS + 1];
    int64_t lds_pi[MAX_LAYERS + 1], lds_vf[MAX_LAYERS + 1];
    forward(&p, theta, wt, B, x, ws, mean, value, acts_pi, lds_pi, acts_vf, lds_vf);
    return 0;
}

/* The rollout's policy step on x [B, D]: the forward, then the Gaussian's sample and log-density
 * as fused.NumpyPolicy computes them, from SB3's standard-normal draw noise [B, A] and the
 * caller's std = exp(log_std), two_var = 2 std^2 and logp_const = -(sum log_std + A log sqrt(2 pi)):
 * actions = mean + noise std, log_prob = logp_const - sum_j (actions - mean)_j^2 / two_var_j. */
int ppo_policy_step(const int32_t *spec, const float *theta, const float *wt, int B, const float *x, float *ws,
                    const float *noise, const float *std, const float *two_var, float logp_const, float *actions,
                    float *value, float *log_prob) {
    Spec p;
    if (read_spec(spec, &p)) return -1;
    const int A = p.A;
    float *mean = ws + forward_floats(&p, B);
    const float *acts_pi[MAX_LAYERS + 1], *acts_vf[MAX_LAYERS + 1];
    int64_t lds_pi[MAX_LAYERS + 1], lds_vf[MAX_LAYERS + 1];
    forward(&p, theta, wt, B, x, ws, mean, value, acts_pi, lds_pi, acts_vf, lds_vf);
    for (int b = 0; b < B; ++b) {
        float s = 0.0f;
        for (int j = 0; j < A; ++j) {
            const float a = mean[b * A + j] + noise[b * A + j] * std[j], d = a - mean[b * A + j];
            actions[b * A + j] = a;
            s += d * d / two_var[j];
        }
        log_prob[b] = logp_const - s;
    }
    return 0;
}

/* tanh of n floats as the layers compute it (for the tests' accuracy check). */
void ppo_tanh(int64_t n, const float *x, float *out) {
    for (int64_t i = 0; i < n; i += V8) {
        const int k = n - i < V8 ? (int)(n - i) : V8;
        vstore_masked(out + i, k, vtanh(vload_masked(x + i, k)));
    }
}

/* gW [out, in] = g^T [out, B] @ x [B, in] and gb [out] = sum over rows of g, in row order. A wide
 * layer (out >= 16) is computed transposed, gW^T = x^T g into `scratch` ([in, out] floats), and
 * transposed back: its rows of g are whole vectors (the other way, in = 114 observation features
 * leave masked edges in every row block; measured 79 against 130 us for the first layers). */
static void weight_grads(int B, int out, int in, const float *g, int64_t ldg, const float *x, int64_t ldx, float *gw,
                         float *gb, float *scratch) {
    if (out >= 2 * V8) {
        gemm(in, out, B, x, 1, ldx, g, ldg, scratch, out);
        transpose_into(scratch, in, out, gw);
    } else {
        gemm(out, in, B, g, 1, ldg, x, ldx, gw, in);
    }
    for (int n = 0; n < out; n += V8) {
        const int k = out - n < V8 ? out - n : V8;
        v8f s = vsplat(0.0f);
        for (int b = 0; b < B; ++b) s += vload_masked(g + b * ldg + n, k);
        vstore_masked(gb + n, k, s);
    }
}

/* g [B, n] (stride ldg) *= 1 - h^2 (h: the tanh layer's output, stride ldh) */
static void tanh_grad(int B, int n, float *g, int64_t ldg, const float *h, int64_t ldh) {
    for (int b = 0; b < B; ++b)
        for (int j = 0; j < n; j += V8) {
            const int k = n - j < V8 ? n - j : V8;
            const v8f hv = vload_masked(h + b * ldh + j, k);
            vstore_masked(g + b * ldg + j, k, vload_masked(g + b * ldg + j, k) * (1.0f - hv * hv));
        }
}

/*
 * Forward and backward of one minibatch of B into grad (theta's layout; every entry written):
 * obs [B, D], actions [B, A], old_values, old_log_prob, advantages, returns [B]. coef: clip_range,
 * clip_range_vf (NaN: no value clipping), normalize_advantage (0/1), ent_coef, vf_coef,
 * LOG_SQRT_2PI, ENTROPY_CONST. stats out: policy_loss, value_loss, entropy_loss, loss,
 * clip_fraction, approx_kl. Uses wt as scratch: the transposes of theta for the forward, then each
 * weight's transposed gradient (so wt holds no transposes afterwards).
 */
int ppo_loss_grad(const int32_t *spec, const float *theta, float *wt, float *grad, int B, const float *obs,
                  const float *actions, const float *old_values, const float *old_log_prob, const float *advantages,
                  const float *returns, const double *coef, float *ws, double *stats) {
    Spec p;
    if (read_spec(spec, &p) || B < 1) return -1;
    ppo_transpose(spec, theta, wt);
    const double clip = coef[0], clip_vf = coef[1], ent_coef = coef[3], vf_coef = coef[4];
    const int A = p.A;
    const float *log_std = theta + p.log_std;
    const float *acts_pi[MAX_LAYERS + 1], *acts_vf[MAX_LAYERS + 1];
    int64_t lds_pi[MAX_LAYERS + 1], lds_vf[MAX_LAYERS + 1];
    float *mean = ws + forward_floats(&p, B), *values = mean + (int64_t)B * A;
    forward(&p, theta, wt, B, obs, ws, mean, values, acts_pi, lds_pi, acts_vf, lds_vf);

    const int widest = widest_width(&p);
    float *ga = values + B, *gb = ga + (int64_t)B * widest, *g1 = gb + (int64_t)B * widest;
    float *d_mean = g1 + (int64_t)B * p.H1, *diff = d_mean + (int64_t)B * A;
    float *adv = diff + (int64_t)B * A, *ratio = adv + B, *d_logp = ratio + B, *d_values = d_logp + B;
    float *log_ratio = d_values + B;

    /* the Gaussian: inv_var = exp(-2 log_std), log_prob, entropy */
    float inv_var[64];
    if (A > 64) return -1;
    float log_std_sum = 0.0f;
    for (int j = 0; j < A; ++j) inv_var[j] = expf(-2.0f * log_std[j]), log_std_sum += log_std[j];
    const float logp_shift = log_std_sum + (float)(coef[5] * A);
    const float entropy = (float)(coef[6] * A) + log_std_sum;

    /* advantages, normalised with the unbiased SD (two passes, in double) */
    double mean_adv = 0.0, var_adv = 0.0;
    for (int b = 0; b < B; ++b) mean_adv += advantages[b];
    mean_adv /= B;
    for (int b = 0; b < B; ++b) var_adv += (advantages[b] - mean_adv) * (advantages[b] - mean_adv);
    const int norm = coef[2] != 0.0 && B > 1;
    const float adv_mean = (float)mean_adv, adv_scale = norm ? (float)(sqrt(var_adv / (B - 1)) + 1e-8) : 1.0f;
    for (int b = 0; b < B; ++b) adv[b] = norm ? (advantages[b] - adv_mean) / adv_scale : advantages[b];

    double policy_loss = 0.0, value_loss = 0.0, clipped = 0.0, approx_kl = 0.0;
    const float lo = (float)(1.0 - clip), hi = (float)(1.0 + clip), inv_n = -1.0f / (float)B;
    const float vf_scale = (float)(-2.0 * vf_coef / B);
    for (int b = 0; b < B; ++b) {
        float z2sum = 0.0f;
        for (int j = 0; j < A; ++j) {
            const float d = actions[b * A + j] - mean[b * A + j];
            diff[b * A + j] = d;
            z2sum += d * d * inv_var[j];
        }
        const float log_prob = -0.5f * z2sum - logp_shift;
        log_ratio[b] = log_prob - old_log_prob[b];
        const float r = expf(log_ratio[b]);
        ratio[b] = r;
        const float rc = r < lo ? lo : (r > hi ? hi : r);
        const float s1 = adv[b] * r, s2 = adv[b] * rc;
        policy_loss += s1 < s2 ? s1 : s2;
        /* the unclipped branch carries the gradient where it is the minimum (ties included) */
        d_logp[b] = (s1 <= s2 ? adv[b] : 0.0f) * r * inv_n;
        clipped += fabsf(r - 1.0f) > (float)clip;
        approx_kl += (double)((r - 1.0f) - log_ratio[b]);
        float pred = values[b], pass = 1.0f;
        if (!isnan(clip_vf)) {
            const float dv = values[b] - old_values[b], c = (float)clip_vf;
            pred = old_values[b] + (dv < -c ? -c : (dv > c ? c : dv));
            pass = fabsf(dv) <= c ? 1.0f : 0.0f;
        }
        const float err = returns[b] - pred;
        value_loss += (double)(err * err);
        d_values[b] = pass * err * vf_scale;
    }
    stats[0] = -policy_loss / B;
    stats[1] = value_loss / B;
    stats[2] = -(double)entropy;
    stats[3] = stats[0] + ent_coef * stats[2] + vf_coef * stats[1];
    stats[4] = clipped / B;
    stats[5] = approx_kl / B;

    /* log_std: sum over rows of d_logp (z2 - 1), less ent_coef */
    float *g_log_std = grad + p.log_std;
    for (int j = 0; j < A; ++j) g_log_std[j] = 0.0f;
    for (int b = 0; b < B; ++b)
        for (int j = 0; j < A; ++j) {
            const float d = diff[b * A + j], z2 = d * d * inv_var[j];
            g_log_std[j] += d_logp[b] * (z2 - 1.0f);
            d_mean[b * A + j] = d_logp[b] * d * inv_var[j];
        }
    for (int j = 0; j < A; ++j) g_log_std[j] -= (float)ent_coef;

    /* heads */
    const int hp = pi_width(&p), hv = vf_width(&p), npi = p.n_pi, nvf = p.n_vf;
    weight_grads(B, A, hp, d_mean, A, acts_pi[npi], lds_pi[npi], grad + p.wa, grad + p.ba, wt + p.wa);
    weight_grads(B, 1, hv, d_values, 1, acts_vf[nvf], lds_vf[nvf], grad + p.wv, grad + p.bv, wt + p.wv);

    /* back through each network's further layers into its columns of g1 [B, H1] */
    for (int net = 0; net < 2; ++net) {
        const Layer *ls = net ? p.vf : p.pi;
        const int n_layers = net ? nvf : npi;
        const float **acts = net ? acts_vf : acts_pi;
        const int64_t *lds = net ? lds_vf : lds_pi;
        const int width = net ? hv : hp;
        /* d/d(the net's last output) = d_head @ W_head ([B, out] @ [out, width]) */
        float *g = ga, *spare = gb;
        if (net) gemm(B, width, 1, d_values, 1, 1, theta + p.wv, width, g, width);
        else gemm(B, width, A, d_mean, A, 1, theta + p.wa, width, g, width);
        for (int k = n_layers - 1; k >= 0; --k) {
            tanh_grad(B, ls[k].out, g, ls[k].out, acts[k + 1], lds[k + 1]);
            weight_grads(B, ls[k].out, ls[k].in, g, ls[k].out, acts[k], lds[k], grad + ls[k].w, grad + ls[k].b,
                         wt + ls[k].w);
            /* d/d(input) = g @ W ([B, out] @ [out, in]); the first input's lands in g1 */
            float *dst = k ? spare : g1 + (net ? p.W : 0);
            const int64_t ldd = k ? ls[k].in : p.H1;
            gemm(B, ls[k].in, ls[k].out, g, ls[k].out, 1, theta + ls[k].w, ls[k].in, dst, ldd);
            if (k) spare = g, g = dst;
        }
        if (n_layers == 0) /* no further layers: the head's gradient is the first layers' */
            for (int b = 0; b < B; ++b) memcpy(g1 + b * p.H1 + (net ? p.W : 0), g + (int64_t)b * width, width * sizeof(float));
    }
    tanh_grad(B, p.H1, g1, p.H1, acts_pi[0], p.H1);
    weight_grads(B, p.H1, p.D, g1, p.H1, obs, p.D, grad + p.w1, grad + p.b1, wt + p.w1);
    return 0;
}

/*
 * clip_grad_norm_(max_norm) over the whole gradient (the squares summed in 8 float lanes, lane l
 * taking the indices = l mod 8, then the lanes in a fixed tree; the coefficient max_norm / (norm +
 * 1e-6) applied when below 1), then one Adam step (torch's formulas, as fused.py writes them) on
 * theta, m, v of n floats. step: the count after this step.
 */
void ppo_clip_adam(int64_t n, float *theta, float *grad, float *m, float *v, double max_norm, double lr, double beta1,
                   double beta2, double eps, double step) {
    v8f acc = vsplat(0.0f);
    for (int64_t i = 0; i < n; i += V8) {
        const int k = n - i < V8 ? (int)(n - i) : V8;
        const v8f g = vload_masked(grad + i, k);
        acc += g * g;
    }
    const double coef = max_norm / (sqrt((double)vhsum(acc)) + 1e-6);
    const float c = (float)coef;
    const float w1 = (float)(1.0 - beta1), b2 = (float)beta2, w2 = (float)(1.0 - beta2);
    const float bc2 = (float)(1.0 / sqrt(1.0 - pow(beta2, step))), e = (float)eps;
    const float step_size = (float)(lr / (1.0 - pow(beta1, step)));
    const v8f cv = vsplat(coef < 1.0 ? c : 1.0f), w1v = vsplat(w1), b2v = vsplat(b2), w2v = vsplat(w2);
    const v8f bc2v = vsplat(bc2), ev = vsplat(e), ssv = vsplat(step_size);
    for (int64_t i = 0; i < n; i += V8) { /* the clip multiplies by 1 when inactive: exact */
        const int k = n - i < V8 ? (int)(n - i) : V8;
        const v8f g = vload_masked(grad + i, k) * cv, mo = vload_masked(m + i, k), vo = vload_masked(v + i, k);
        const v8f mi = mo + w1v * (g - mo);
        const v8f vi = vo * b2v + w2v * g * g;
        vstore_masked(grad + i, k, g);
        vstore_masked(m + i, k, mi);
        vstore_masked(v + i, k, vi);
        vstore_masked(theta + i, k, vload_masked(theta + i, k) - ssv * (mi / (vsqrt(vi) * bc2v + ev)));
    }
}
