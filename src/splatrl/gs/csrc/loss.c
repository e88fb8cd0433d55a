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

/* Separable blur of `planes` planes [H, W] (in place) with window win [2r+1], zero padding; plane p
 * is data + ((p / 3) group + p % 3) H W (triples of planes `group` planes apart),
 * as a work-sharing loop over plane rows in each of its two passes (call inside a parallel region
 * with every thread). rows: [planes, H + 2r, W] scratch whose r first and last rows of each plane
 * are zero (the vertical padding); the horizontal pass fills the others. */
static void blur_planes(float *data, int planes, int group, int H, int W, const float *win, int r, float *rows) {
    const int PH = H + 2 * r;
#pragma omp for schedule(static)
    for (int py = 0; py < planes * H; ++py) {
        const int p = py / H, y = py % H;
        float row[W + 2 * r], out[W]; /* the zero-padded source row; the filtered row */
        memset(row, 0, sizeof(float) * r);
        memcpy(row + r, data + (((size_t)(p / 3) * group + p % 3) * H + y) * W, sizeof(float) * W);
        memset(row + r + W, 0, sizeof(float) * r);
        /* taps outermost, so the inner loop runs along x and vectorises */
        for (int x = 0; x < W; ++x) out[x] = 0.0f;
        for (int t = 0; t <= 2 * r; ++t) {
            const float wt = win[t];
            for (int x = 0; x < W; ++x) out[x] += wt * row[x + t];
        }
        memcpy(rows + ((size_t)p * PH + y + r) * W, out, sizeof(float) * W);
    }
    /* vertical: the 2r+1 filtered rows around each output row (implicit barrier above) */
#pragma omp for schedule(static)
    for (int py = 0; py < planes * H; ++py) {
        const int p = py / H, y = py % H;
        float *dst = data + (((size_t)(p / 3) * group + p % 3) * H + y) * W;
        for (int x = 0; x < W; ++x) dst[x] = 0.0f;
        for (int t = 0; t <= 2 * r; ++t) {
            const float *src = rows + ((size_t)p * PH + y + t) * W, wt = win[t];
            for (int x = 0; x < W; ++x) dst[x] += wt * src[x];
        }
    }
}

/*
 * pred, target [H, W, 3] (HWC, as rendered); win [2r+1]; lambda in [0, 1].
 * Writes out[0] = loss, out[1] = L1, out[2] = SSIM. If grad_loss / grad_l1 are non-NULL they get
 * d loss / d pred and d L1 / d pred [H, W, 3]. Returns 0, or -1 when out of memory.
 * Parallel over image rows on nthreads threads (0: OpenMP's default). The sums are made per
 * channel row in float and across rows in double in a fixed order, so the result does not depend
 * on the number of threads.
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
    const int want_grad = grad_loss != NULL;
    float *pl[9]; /* the derivative planes: 0-2, 6-8, 12-14 */
    for (int c = 0; c < 3; ++c) pl[c] = st + (0 * 3 + c) * HW, pl[3 + c] = st + (2 * 3 + c) * HW, pl[6 + c] = st + (4 * 3 + c) * HW;
    const float inv_n = 1.0f / (float)N, l1_w = (1.0f - lambda) * inv_n, ssim_w = -lambda * inv_n;
    const int nth = gs_region_threads(nthreads);
#pragma omp parallel num_threads(nth)
    {
#pragma omp for schedule(static)
        for (int y0 = 0; y0 < H; ++y0)
            for (int c = 0; c < 3; ++c) {
                float *px = st + (0 * 3 + c) * HW, *py = st + (1 * 3 + c) * HW, *pxx = st + (2 * 3 + c) * HW,
                      *pyy = st + (3 * 3 + c) * HW, *pxy = st + (4 * 3 + c) * HW;
                float l1 = 0.0f; /* float sums along a row (vectorised), double across rows */
                const size_t i0 = (size_t)y0 * W;
#pragma omp simd reduction(+ : l1)
                for (size_t i = i0; i < i0 + W; ++i) {
                    const float x = pred[3 * i + c], y = target[3 * i + c];
                    px[i] = x, py[i] = y, pxx[i] = x * x, pyy[i] = y * y, pxy[i] = x * y;
                    l1 += fabsf(x - y);
                }
                row_l1[c * H + y0] = l1;
            }
        blur_planes(st, 15, 3, H, W, win, r, rows);
        /* dS/d mu_x, dS/d E[x^2], dS/d E[xy] overwrite the planes of mu_x, E[x^2], E[xy] */
#pragma omp for schedule(static)
        for (int y0 = 0; y0 < H; ++y0)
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
                row_ssim[c * H + y0] = ssim;
            }
        if (want_grad) {
            blur_planes(st, 9, 6, H, W, win, r, rows); /* planes 0-2, 6-8, 12-14 */
#pragma omp for schedule(static)
            for (int y0 = 0; y0 < H; ++y0)
                for (size_t i = (size_t)y0 * W; i < (size_t)(y0 + 1) * W; ++i)
                    for (int c = 0; c < 3; ++c) {
                        const float x = pred[3 * i + c], y = target[3 * i + c], d = x - y;
                        const float sgn = d > 0.0f ? 1.0f : (d < 0.0f ? -1.0f : 0.0f);
                        const float ds = pl[c][i] + 2.0f * x * pl[3 + c][i] + y * pl[6 + c][i];
                        grad_loss[3 * i + c] = l1_w * sgn + ssim_w * ds;
                        grad_l1[3 * i + c] = inv_n * sgn;
                    }
        }
    }
    double l1 = 0.0, ssim = 0.0;
    for (int k = 0; k < 3 * H; ++k) l1 += row_l1[k], ssim += row_ssim[k];
    out[0] = (1.0 - lambda) * (l1 / N) + lambda * (1.0 - ssim / N);
    out[1] = l1 / N;
    out[2] = ssim / N;
    return 0;
}
