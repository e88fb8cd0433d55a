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

#define SSIM_C1 (0.01f * 0.01f)
#define SSIM_C2 (0.03f * 0.03f)

/* In-place separable blur of `planes` planes [H, W] with window win [2r+1], zero padding.
 * pad: scratch of (H + 2r) * (W + 2r) floats. */
static void blur_planes(float *data, int planes, int H, int W, const float *win, int r, float *pad) {
    const size_t scratch = (size_t)(H + 2 * r) * (W + 2 * r);
    for (int p = 0; p < planes; ++p) {
        float *img = data + (size_t)p * H * W;
        const int PW = W + 2 * r;
        /* horizontal: rows of the zero-padded copy; result into rows r..r+H-1 of pad, columns 0..W-1 */
        memset(pad, 0, sizeof(float) * scratch);
        for (int y = 0; y < H; ++y) {
            float *row = pad + (size_t)(y + r) * PW;
            memcpy(row + r, img + (size_t)y * W, sizeof(float) * W);
            /* taps outermost, so the inner loop runs along x and vectorises (same sum order) */
            float out[W];
            for (int x = 0; x < W; ++x) out[x] = 0.0f;
            for (int t = 0; t <= 2 * r; ++t) {
                const float wt = win[t];
                for (int x = 0; x < W; ++x) out[x] += wt * row[x + t];
            }
            memcpy(row, out, sizeof(float) * W);
            memset(row + W, 0, sizeof(float) * 2 * r);
        }
        /* vertical: accumulate the 2r+1 padded rows around each output row */
        for (int y = 0; y < H; ++y) {
            float *dst = img + (size_t)y * W;
            for (int x = 0; x < W; ++x) dst[x] = 0.0f;
            for (int t = 0; t <= 2 * r; ++t) {
                const float *src = pad + (size_t)(y + t) * PW, wt = win[t];
                for (int x = 0; x < W; ++x) dst[x] += wt * src[x];
            }
        }
    }
}

/*
 * pred, target [H, W, 3] (HWC, as rendered); win [2r+1]; lambda in [0, 1].
 * Writes out[0] = loss, out[1] = L1, out[2] = SSIM. If grad_loss / grad_l1 are non-NULL they get
 * d loss / d pred and d L1 / d pred [H, W, 3]. Returns 0, or -1 when out of memory.
 * Single-threaded: about a millisecond at 128x128, and a parallel region costs more than it
 * saves once the cores are shared with other work.
 */
int gs_photometric_loss(int H, int W, const float *pred, const float *target, const float *win, int r,
                        float lambda, double *out, float *grad_loss, float *grad_l1) {
    const size_t HW = (size_t)H * W, N = 3 * HW;
    /* 15 planes: x, y, x^2, y^2, xy per channel; blurred in place to mu_x, mu_y, E[.] */
    float *st = (float *)malloc(sizeof(float) * 15 * HW);
    float *tmp = (float *)malloc(sizeof(float) * (size_t)(H + 2 * r) * (W + 2 * r));
    if (!st || !tmp) {
        free(st);
        free(tmp);
        return -1;
    }
    /* channel by channel: five output streams at once (fifteen, 64 KiB apart at 128x128, would
     * thrash the L1 sets and cost more than the blur) */
    double l1 = 0.0;
    for (int c = 0; c < 3; ++c) {
        float *px = st + (0 * 3 + c) * HW, *py = st + (1 * 3 + c) * HW, *pxx = st + (2 * 3 + c) * HW,
              *pyy = st + (3 * 3 + c) * HW, *pxy = st + (4 * 3 + c) * HW;
        for (int y0 = 0; y0 < H; ++y0) { /* float sums along a row (vectorised), double across rows */
            float row_l1 = 0.0f;
            const size_t i0 = (size_t)y0 * W;
#pragma omp simd reduction(+ : row_l1)
            for (size_t i = i0; i < i0 + W; ++i) {
                const float x = pred[3 * i + c], y = target[3 * i + c];
                px[i] = x, py[i] = y, pxx[i] = x * x, pyy[i] = y * y, pxy[i] = x * y;
                row_l1 += fabsf(x - y);
            }
            l1 += row_l1;
        }
    }
    blur_planes(st, 15, H, W, win, r, tmp);
    double ssim = 0.0;
    const int want_grad = grad_loss != NULL;
    /* dS/d mu_x, dS/d E[x^2], dS/d E[xy] overwrite the planes of mu_x, E[x^2], E[xy] */
    for (int c = 0; c < 3; ++c)
        for (int y0 = 0; y0 < H; ++y0) {
            float row_ssim = 0.0f;
            const size_t i0 = (size_t)y0 * W;
            float *mxp = st + (0 * 3 + c) * HW, *exxp = st + (2 * 3 + c) * HW, *exyp = st + (4 * 3 + c) * HW;
            const float *myp = st + (1 * 3 + c) * HW, *eyyp = st + (3 * 3 + c) * HW;
#pragma omp simd reduction(+ : row_ssim)
            for (size_t i = i0; i < i0 + W; ++i) {
                const float mx = mxp[i], my = myp[i], exx = exxp[i], eyy = eyyp[i], exy = exyp[i];
                const float a1 = 2.0f * mx * my + SSIM_C1, a2 = 2.0f * (exy - mx * my) + SSIM_C2;
                const float b1 = mx * mx + my * my + SSIM_C1, b2 = (exx - mx * mx) + (eyy - my * my) + SSIM_C2;
                const float s = (a1 * a2) / (b1 * b2);
                row_ssim += s;
                if (want_grad) {
                    mxp[i] = (2.0f * my * a2 - 2.0f * my * a1) / (b1 * b2) - s * (2.0f * mx / b1 - 2.0f * mx / b2);
                    exxp[i] = -s / b2;
                    exyp[i] = 2.0f * a1 / (b1 * b2);
                }
            }
            ssim += row_ssim;
        }
    out[0] = (1.0 - lambda) * (l1 / N) + lambda * (1.0 - ssim / N);
    out[1] = l1 / N;
    out[2] = ssim / N;
    if (want_grad) {
        float *pl[9];
        for (int c = 0; c < 3; ++c) pl[c] = st + (0 * 3 + c) * HW, pl[3 + c] = st + (2 * 3 + c) * HW, pl[6 + c] = st + (4 * 3 + c) * HW;
        /* the three derivative groups are planes 0-2, 6-8, 12-14: blur each contiguous group */
        blur_planes(pl[0], 3, H, W, win, r, tmp);
        blur_planes(pl[3], 3, H, W, win, r, tmp);
        blur_planes(pl[6], 3, H, W, win, r, tmp);
        const float inv_n = 1.0f / (float)N, l1_w = (1.0f - lambda) * inv_n, ssim_w = -lambda * inv_n;
        for (int c = 0; c < 3; ++c)
#pragma omp simd
            for (size_t i = 0; i < HW; ++i) {
                const float x = pred[3 * i + c], y = target[3 * i + c], d = x - y;
                const float sgn = d > 0.0f ? 1.0f : (d < 0.0f ? -1.0f : 0.0f);
                const float ds = pl[c][i] + 2.0f * x * pl[3 + c][i] + y * pl[6 + c][i];
                grad_loss[3 * i + c] = l1_w * sgn + ssim_w * ds;
                grad_l1[3 * i + c] = inv_n * sgn;
            }
    }
    free(st);
    free(tmp);
    return 0;
}
