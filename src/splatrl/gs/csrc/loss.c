/*
 * The photometric loss of splatrl/gs/train.py, (1 - lambda) L1 + lambda (1 - SSIM), with its
 * gradient, for one [H, W, 3] image pair. SSIM uses the 11-tap Gaussian window of 3DGS applied as
 * two separable 1D passes with zero padding (the same filter as train.py's banded-matrix GEMMs,
 * its torch reference). The window is symmetric, so the adjoint of the blur is the blur itself:
 * the gradient is blur(dS/d mu_x) + 2 x blur(dS/d E[x^2]) + y blur(dS/d E[xy]).
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "threads.h"

#define SSIM_C1 (0.01f * 0.01f)
#define SSIM_C2 (0.03f * 0.03f)

/* Scratch kept across calls on the calling thread (1.3 MB at 128x128): no call allocates. */
static _Thread_local struct {
    float *p;
    size_t size;
} loss_buf;

static float *loss_scratch(size_t floats) {
    if (loss_buf.size < floats) {
        free(loss_buf.p);
        loss_buf.p = (float *)malloc(sizeof(float) * floats);
        loss_buf.size = loss_buf.p ? floats : 0;
    }
    return loss_buf.p;
}

/* One loss call: the images, the scratch planes and the phase's blur planes, for the work items of
 * its phases (each phase one gs_parallel_range over rows). Plane p of a blur is
 * data + ((p / 3) group + p % 3) H W (triples of planes `group` planes apart). */
typedef struct {
    int H, W, r, want_grad;
    const float *pred, *target, *win;
    float *st, *rows, *row_l1, *row_ssim, *grad_loss, *grad_l1, *pl[9];
    float l1_w, ssim_w, inv_n;
    float *data; /* the blur's planes */
    int group;
} LossJob;

static inline float *blur_plane(const LossJob *job, int p) {
    return job->data + ((size_t)(p / 3) * job->group + p % 3) * job->H * job->W;
}

/* Horizontal pass of the separable blur with window win [2r+1], zero padding, of plane rows
 * [begin, end) (row py: plane py / H, y = py % H) into job->rows [planes, H + 2r, W], whose r first
 * and last rows of each plane are zero (the vertical padding). */
static void blur_rows_h(void *ctx, int64_t begin, int64_t end) {
    const LossJob *job = (const LossJob *)ctx;
    const int H = job->H, W = job->W, r = job->r, PH = H + 2 * r;
    for (int64_t py = begin; py < end; ++py) {
        const int p = (int)(py / H), y = (int)(py % H);
        float row[W + 2 * r], out[W]; /* the zero-padded source row; the filtered row */
        memset(row, 0, sizeof(float) * r);
        memcpy(row + r, blur_plane(job, p) + (size_t)y * W, sizeof(float) * W);
        memset(row + r + W, 0, sizeof(float) * r);
        /* taps outermost, so the inner loop runs along x and vectorises */
        for (int x = 0; x < W; ++x) out[x] = 0.0f;
        for (int t = 0; t <= 2 * r; ++t) {
            const float wt = job->win[t];
            for (int x = 0; x < W; ++x) out[x] += wt * row[x + t];
        }
        memcpy(job->rows + ((size_t)p * PH + y + r) * W, out, sizeof(float) * W);
    }
}

/* Vertical pass: each output row from the 2r+1 horizontally filtered rows around it, in place. */
static void blur_rows_v(void *ctx, int64_t begin, int64_t end) {
    const LossJob *job = (const LossJob *)ctx;
    const int H = job->H, W = job->W, r = job->r, PH = H + 2 * r;
    for (int64_t py = begin; py < end; ++py) {
        const int p = (int)(py / H), y = (int)(py % H);
        float *dst = blur_plane(job, p) + (size_t)y * W;
        for (int x = 0; x < W; ++x) dst[x] = 0.0f;
        for (int t = 0; t <= 2 * r; ++t) {
            const float *src = job->rows + ((size_t)p * PH + y + t) * W, wt = job->win[t];
            for (int x = 0; x < W; ++x) dst[x] += wt * src[x];
        }
    }
}

#define BLUR_ROWS 16 /* plane rows per work item */
#define IMAGE_ROWS 4 /* image rows per work item of the other phases */

/* Separable blur of `planes` planes [H, W] in place (see LossJob for the planes), one pass after the other. */
static void blur_planes(LossJob *job, int nthreads, float *data, int planes, int group) {
    job->data = data, job->group = group;
    gs_parallel_range(nthreads, (int64_t)planes * job->H, BLUR_ROWS, blur_rows_h, job);
    gs_parallel_range(nthreads, (int64_t)planes * job->H, BLUR_ROWS, blur_rows_v, job);
}

/* The 15 planes x, y, x^2, y^2, xy per channel (plane 3 k + c) of image rows [begin, end), and the rows' L1 sums. */
static void loss_planes(void *ctx, int64_t begin, int64_t end) {
    const LossJob *job = (const LossJob *)ctx;
    const size_t HW = (size_t)job->H * job->W;
    const int W = job->W;
    const float *pred = job->pred, *target = job->target;
    for (int y0 = (int)begin; y0 < end; ++y0)
        for (int c = 0; c < 3; ++c) {
            float *px = job->st + (0 * 3 + c) * HW, *py = job->st + (1 * 3 + c) * HW, *pxx = job->st + (2 * 3 + c) * HW,
                  *pyy = job->st + (3 * 3 + c) * HW, *pxy = job->st + (4 * 3 + c) * HW;
            float l1 = 0.0f; /* float sums along a row (vectorised), double across rows */
            const size_t i0 = (size_t)y0 * W;
#pragma omp simd reduction(+ : l1)
            for (size_t i = i0; i < i0 + W; ++i) {
                const float x = pred[3 * i + c], y = target[3 * i + c];
                px[i] = x, py[i] = y, pxx[i] = x * x, pyy[i] = y * y, pxy[i] = x * y;
                l1 += fabsf(x - y);
            }
            job->row_l1[c * job->H + y0] = l1;
        }
}

/* SSIM of image rows [begin, end) (row sums), and dS/d mu_x, dS/d E[x^2], dS/d E[xy] over the
 * planes of mu_x, E[x^2], E[xy] when the gradient is wanted. */
static void loss_ssim(void *ctx, int64_t begin, int64_t end) {
    const LossJob *job = (const LossJob *)ctx;
    const size_t HW = (size_t)job->H * job->W;
    const int W = job->W, want_grad = job->want_grad;
    float *st = job->st;
    for (int y0 = (int)begin; y0 < end; ++y0)
        for (int c = 0; c < 3; ++c) {
            float ssim = 0.0f;
            const size_t i0 = (size_t)y0 * W;
            float *mxp = st + (0 * 3 + c) * HW, *exxp = st + (2 * 3 + c) * HW, *exyp = st + (4 * 3 + c) * HW;
            const float *myp = st + (1 * 3 + c) * HW, *eyyp = st + (3 * 3 + c) * HW;
#pragma omp simd reduction(+ : ssim)
            for (size_t i = i0; i < i0 + W; ++i) {
                const float mx = mxp[i], my = myp[i], exx = exxp[i], eyy = eyyp[i], exy = exyp[i];
                const float a1 = 2.0f * mx * my + SSIM_C1, a2 = 2.0f * (exy - mx * my) + SSIM_C2;
                const float b1 = mx * mx + my * my + SSIM_C1, b2 = (exx - mx * mx) + (eyy - my * my) + SSIM_C2;
                const float s = (a1 * a2) / (b1 * b2);
                ssim += s;
                if (want_grad) {
                    mxp[i] = (2.0f * my * a2 - 2.0f * my * a1) / (b1 * b2) - s * (2.0f * mx / b1 - 2.0f * mx / b2);
                    exxp[i] = -s / b2;
                    exyp[i] = 2.0f * a1 / (b1 * b2);
                }
            }
            job->row_ssim[c * job->H + y0] = ssim;
        }
}

/* d loss / d pred and d L1 / d pred of image rows [begin, end) from the blurred derivative planes. */
static void loss_grad(void *ctx, int64_t begin, int64_t end) {
    const LossJob *job = (const LossJob *)ctx;
    const int W = job->W;
    float *const *pl = job->pl;
    for (int y0 = (int)begin; y0 < end; ++y0)
        for (size_t i = (size_t)y0 * W; i < (size_t)(y0 + 1) * W; ++i)
            for (int c = 0; c < 3; ++c) {
                const float x = job->pred[3 * i + c], y = job->target[3 * i + c], d = x - y;
                const float sgn = d > 0.0f ? 1.0f : (d < 0.0f ? -1.0f : 0.0f);
                const float ds = pl[c][i] + 2.0f * x * pl[3 + c][i] + y * pl[6 + c][i];
                job->grad_loss[3 * i + c] = job->l1_w * sgn + job->ssim_w * ds;
                job->grad_l1[3 * i + c] = job->inv_n * sgn;
            }
}

/*
 * pred, target [H, W, 3] (HWC, as rendered); win [2r+1]; lambda in [0, 1].
 * Writes out[0] = loss, out[1] = L1, out[2] = SSIM. If grad_loss / grad_l1 are non-NULL they get
 * d loss / d pred and d L1 / d pred [H, W, 3]. Returns 0, or -1 when out of memory.
 * Parallel over image rows on nthreads threads (0: every CPU). The sums are made per channel row
 * in float and across rows in double in a fixed order, so the result does not depend on the
 * number of threads.
 */
int gs_photometric_loss(int H, int W, const float *pred, const float *target, const float *win, int r,
                        float lambda, double *out, float *grad_loss, float *grad_l1, int nthreads) {
    const size_t HW = (size_t)H * W, N = 3 * HW, PH = (size_t)H + 2 * r;
    /* 15 planes: x, y, x^2, y^2, xy per channel (plane 3 k + c), blurred in place to mu_x, mu_y,
     * E[.]; then the blur's row scratch for 15 planes; then per channel row L1 and SSIM sums */
    float *st = loss_scratch(15 * HW + 15 * PH * W + 6 * (size_t)H);
    if (!st) return -1;
    float *rows = st + 15 * HW, *row_l1 = rows + 15 * PH * W, *row_ssim = row_l1 + 3 * (size_t)H;
    for (int p = 0; p < 15; ++p) { /* the vertical zero padding of each plane */
        memset(rows + (size_t)p * PH * W, 0, sizeof(float) * (size_t)r * W);
        memset(rows + ((size_t)p * PH + r + H) * W, 0, sizeof(float) * (size_t)r * W);
    }
    const float inv_n = 1.0f / (float)N;
    LossJob job = {H, W, r, grad_loss != NULL, pred, target, win, st, rows, row_l1, row_ssim, grad_loss, grad_l1,
                   .l1_w = (1.0f - lambda) * inv_n, .ssim_w = -lambda * inv_n, .inv_n = inv_n};
    /* the derivative planes: 0-2, 6-8, 12-14 */
    for (int c = 0; c < 3; ++c)
        job.pl[c] = st + (0 * 3 + c) * HW, job.pl[3 + c] = st + (2 * 3 + c) * HW, job.pl[6 + c] = st + (4 * 3 + c) * HW;
    gs_parallel_range(nthreads, H, IMAGE_ROWS, loss_planes, &job);
    blur_planes(&job, nthreads, st, 15, 3);
    gs_parallel_range(nthreads, H, IMAGE_ROWS, loss_ssim, &job);
    if (job.want_grad) {
        blur_planes(&job, nthreads, st, 9, 6); /* planes 0-2, 6-8, 12-14 */
        gs_parallel_range(nthreads, H, IMAGE_ROWS, loss_grad, &job);
    }
    double l1 = 0.0, ssim = 0.0;
    for (int k = 0; k < 3 * H; ++k) l1 += row_l1[k], ssim += row_ssim[k];
    out[0] = (1.0 - lambda) * (l1 / N) + lambda * (1.0 - ssim / N);
    out[1] = l1 / N;
    out[2] = ssim / N;
    return 0;
}
