/*
 * One Adam step for every parameter group of GS training in one parallel region: the arithmetic of
 * torch.optim.Adam's fused CPU kernel (torch/_fused_adam_, float32, no weight decay, amsgrad or
 * maximize), so that splatrl/gs/train.py's FusedAdam keeps torch's optimizer state, state_dict and
 * results, and torch's own step stays the reference the tests compare against. Per element, with
 * t the step count after its increment:
 *
 *   m = m + (1 - beta1) (g - m)                      (torch: exp_avg.lerp_(grad, 1 - beta1), one FMA)
 *   v = v beta2 + ((1 - beta2) g) g                  (one FMA, see adam_scalar)
 *   p = p - (lr / (1 - beta1^t)) m / (sqrt(v) / sqrt(1 - beta2^t) + eps)
 *
 * with the scalar coefficients computed in double and rounded to float, as torch does. The work is
 * split into chunks of whole cache lines of one tensor; every element is independent, so the result
 * does not depend on the number of threads.
 */
#include <math.h>
#include <stdint.h>
#ifdef __AVX2__
#include <immintrin.h>
#endif

#include "threads.h"

#define ADAM_CHUNK 8192 /* floats per work item (a multiple of 16: 64-byte lines) */

typedef struct {
    float c1, c1_minus_one, beta2, c2, bc2_sqrt, eps, neg_step_size;
    int small_lerp; /* |1 - beta1| < 0.5: m + w (g - m), else g + (w - 1) (g - m), as torch's lerp */
} AdamCoef;

/* torch's scalar tail (elements past the last whole vector of a tensor), whose compiled form fuses
 * the updates of m and v into FMAs; v's differently from the vector loop (there:
 * fma((1 - beta2) g, g, v beta2); here: fma(v, beta2, ((1 - beta2) g) g)). Both orders were found
 * by comparing with torch bit for bit, which tests/test_gs_adam.py checks. */
static inline void adam_scalar(const AdamCoef *k, float *p, const float *g, float *m, float *v) {
    const float gv = *g;
    const float mv = k->small_lerp ? fmaf(k->c1, gv - *m, *m) : fmaf(-(gv - *m), 1.0f - k->c1, gv);
    const float vv = fmaf(*v, k->beta2, k->c2 * gv * gv);
    *m = mv, *v = vv;
    const float denom = sqrtf(vv) / k->bc2_sqrt + k->eps;
    *p = *p + k->neg_step_size * mv / denom;
}

/* Elements [begin, end) of one tensor of `numel`; vectors of 8 from the tensor's start, as torch. */
static void adam_range(const AdamCoef *k, float *p, const float *g, float *m, float *v, int64_t begin,
                       int64_t end, int64_t numel) {
    const int64_t vec_end = numel - numel % 8; /* torch's vector loop covers [0, vec_end) */
    int64_t i = begin;
#ifdef __AVX2__
    const __m256 c1 = _mm256_set1_ps(k->small_lerp ? k->c1 : k->c1_minus_one), beta2 = _mm256_set1_ps(k->beta2),
                 c2 = _mm256_set1_ps(k->c2), bc2 = _mm256_set1_ps(k->bc2_sqrt), eps = _mm256_set1_ps(k->eps),
                 nss = _mm256_set1_ps(k->neg_step_size);
    const int64_t stop = end < vec_end ? end : vec_end;
    for (; i + 8 <= stop; i += 8) {
        const __m256 gv = _mm256_loadu_ps(g + i), mv0 = _mm256_loadu_ps(m + i);
        const __m256 base = k->small_lerp ? mv0 : gv;
        const __m256 mv = _mm256_fmadd_ps(c1, _mm256_sub_ps(gv, mv0), base);
        const __m256 vv = _mm256_fmadd_ps(_mm256_mul_ps(c2, gv), gv, _mm256_mul_ps(_mm256_loadu_ps(v + i), beta2));
        _mm256_storeu_ps(m + i, mv);
        _mm256_storeu_ps(v + i, vv);
        const __m256 denom = _mm256_add_ps(_mm256_div_ps(_mm256_sqrt_ps(vv), bc2), eps);
        const __m256 pv = _mm256_add_ps(_mm256_loadu_ps(p + i), _mm256_div_ps(_mm256_mul_ps(nss, mv), denom));
        _mm256_storeu_ps(p + i, pv);
    }
#endif
    for (; i < end; ++i) {
        if (i < vec_end) { /* a vector element without AVX2: the vector path's operations */
            const float gv = g[i], mv = fmaf(k->small_lerp ? k->c1 : k->c1_minus_one, gv - m[i], k->small_lerp ? m[i] : gv);
            const float vv = fmaf(k->c2 * gv, gv, v[i] * k->beta2);
            m[i] = mv, v[i] = vv;
            p[i] = p[i] + k->neg_step_size * mv / (sqrtf(vv) / k->bc2_sqrt + k->eps);
        } else {
            adam_scalar(k, p + i, g + i, m + i, v + i);
        }
    }
}

/* One step's tensors and coefficients, for its work items (chunks). */
typedef struct {
    const AdamCoef *coef;
    const int64_t *first, *numel, *params, *grads, *exp_avg, *exp_avg_sq;
} AdamJob;

static void adam_chunk(void *ctx, int64_t c) {
    const AdamJob *job = (const AdamJob *)ctx;
    int t = 0;
    while (job->first[t + 1] <= c) ++t;
    const int64_t numel = job->numel[t], begin = (c - job->first[t]) * ADAM_CHUNK;
    const int64_t end = begin + ADAM_CHUNK < numel ? begin + ADAM_CHUNK : numel;
    adam_range(&job->coef[t], (float *)(intptr_t)job->params[t], (const float *)(intptr_t)job->grads[t],
               (float *)(intptr_t)job->exp_avg[t], (float *)(intptr_t)job->exp_avg_sq[t], begin, end, numel);
}

/*
 * n_tensors parameter tensors (float32, contiguous): params[i], grads[i], exp_avg[i], exp_avg_sq[i]
 * of numel[i] elements (pointers as int64), learning rate lr[i] and step count step[i] (already
 * incremented, as torch increments it before the update). Updates params and moments in place.
 */
void gs_adam_step(int n_tensors, const int64_t *numel, const int64_t *params, const int64_t *grads,
                  const int64_t *exp_avg, const int64_t *exp_avg_sq, const double *lr, const double *step,
                  double beta1, double beta2, double eps, int nthreads) {
    enum { MAX_TENSORS = 64 };
    if (n_tensors > MAX_TENSORS) n_tensors = MAX_TENSORS; /* the caller splits larger lists */
    AdamCoef coef[MAX_TENSORS];
    int64_t first[MAX_TENSORS + 1]; /* chunk index of each tensor's first chunk */
    first[0] = 0;
    for (int t = 0; t < n_tensors; ++t) {
        const double bc1 = 1.0 - pow(beta1, step[t]), bc2 = 1.0 - pow(beta2, step[t]);
        const double c1 = 1.0 - beta1;
        coef[t].c1 = (float)c1;
        coef[t].c1_minus_one = (float)c1 - 1.0f;
        coef[t].small_lerp = fabsf((float)c1) < 0.5f;
        coef[t].beta2 = (float)beta2;
        coef[t].c2 = (float)(1.0 - beta2);
        coef[t].bc2_sqrt = (float)sqrt(bc2);
        coef[t].eps = (float)eps;
        coef[t].neg_step_size = (float)(-(lr[t] / bc1));
        first[t + 1] = first[t] + (numel[t] + ADAM_CHUNK - 1) / ADAM_CHUNK;
    }
    AdamJob job = {coef, first, numel, params, grads, exp_avg, exp_avg_sq};
    gs_parallel_for(nthreads, first[n_tensors], adam_chunk, &job);
}
