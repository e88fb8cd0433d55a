/*
 * Tile-based rasterization of projected 2D Gaussians, forward and hand-written backward,
 * parallel over 16x16 tiles (threads.h: the tiles are shared dynamically, the most crowded first).
 * Loaded through ctypes by splatrl/gs/raster.py; all arrays are contiguous float32 / int32 buffers
 * owned by the caller (torch tensors).
 *
 * Conventions (the 3DGS / gsplat ones, see docs/conventions.md):
 *   pixel (x, y) has its centre at (x + 0.5, y + 0.5);
 *   d = mean2d - pixel, power = 0.5 * (a dx^2 + c dy^2) + b dx dy with conic (a, b, c) = Sigma2d^-1;
 *   alpha = min(0.999, opacity * exp(-power)); contributions with alpha < 1/255 are skipped;
 *   a pixel stops at the first Gaussian whose inclusion would take its transmittance below 1e-4.
 * Pixels are processed LANES at a time over the tile-list entries whose pixel box (from the radii)
 * covers them: the forward in 4 x 2 blocks, the backward in rows of 8 (lane groups: the order in
 * which it sums each Gaussian's gradient over pixels). Both compute power, alpha and the
 * transmittance of each pixel with the same operations (gauss_alpha_of), so they make
 * bit-identical decisions about which contributions exist.
 * Gaussians arrive already sorted front to back (`order`), so every tile list is depth sorted.
 * The per-Gaussian half-extents `radii` [n, 2] (x, y) [px] must bound the region where
 * alpha >= 1/255; then the
 * tiling changes nothing in the result, which is what lets the PyTorch reference skip it.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <stdatomic.h>
#include <string.h>

#include "simd.h"
#include "threads.h"

#define TILE 16
#define ALPHA_MIN (1.0f / 255.0f)
#define ALPHA_MAX 0.999f
#define T_MIN 1e-4f
#define MAX_CHANNELS 16
#define LANES V8 /* pixels of one tile row processed together (AVX2: one 256-bit register) */

/* exp(x) for x <= 0 (Cephes expf: range reduction by ln 2, degree-6 polynomial, ~1 ulp). */
static inline v8f vexp(v8f x) {
    const v8f lo = vsplat(-87.0f);
    x = vsel(x < lo, lo, x);
    const v8f magic = vsplat(12582912.0f); /* 1.5 * 2^23: adding it rounds to the nearest integer */
    v8f t = x * 1.44269504088896341f + magic;
    v8i n = (v8i)t - (v8i)magic;
    v8f fn = t - magic;
    x = x - fn * 0.693359375f + fn * 2.12194440e-4f;
    v8f z = x * x;
    v8f y = vsplat(1.9875691500e-4f);
    y = y * x + 1.3981999507e-3f;
    y = y * x + 8.3334519073e-3f;
    y = y * x + 4.1665795894e-2f;
    y = y * x + 1.6666665459e-1f;
    y = y * x + 5.0000001201e-1f;
    y = y * z + x + 1.0f;
    return (v8f)((v8i)y + (n << 23));
}

/* Inclusive tile range [t0, t1] covered by a Gaussian; returns 0 when it covers no pixel. */
static int tile_range(float mx, float my, float rx, float ry, int width, int height, int *tx0,
                      int *tx1, int *ty0, int *ty1) {
    if (!(rx > 0.0f && ry > 0.0f)) return 0;
    /* Far off-screen centres (and NaN) are culled before the float -> int conversions. */
    const float lim = 1e7f;
    if (!(fabsf(mx) < lim && fabsf(my) < lim)) return 0;
    if (rx > lim) rx = lim;
    if (ry > lim) ry = lim;
    /* pixels whose centre lies within [m - r, m + r] */
    int px0 = (int)ceilf(mx - rx - 0.5f), px1 = (int)floorf(mx + rx - 0.5f);
    int py0 = (int)ceilf(my - ry - 0.5f), py1 = (int)floorf(my + ry - 0.5f);
    if (px0 < 0) px0 = 0;
    if (py0 < 0) py0 = 0;
    if (px1 > width - 1) px1 = width - 1;
    if (py1 > height - 1) py1 = height - 1;
    if (px0 > px1 || py0 > py1) return 0;
    *tx0 = px0 / TILE;
    *tx1 = px1 / TILE;
    *ty0 = py0 / TILE;
    *ty1 = py1 / TILE;
    return 1;
}

/* Unsigned key with the order of the float: flip all bits of negatives, the sign bit of the rest. */
static inline uint32_t float_key(float f) {
    uint32_t u;
    memcpy(&u, &f, sizeof u);
    return (u & 0x80000000u) ? ~u : (u | 0x80000000u);
}

/* Stable LSD radix sort of the rendered Gaussians (radii > 0 on both axes) by depth into order
 * [n]; keys: scratch [2n], buf: scratch [n]. Returns how many were written. */
static int64_t depth_sort(int64_t n, const float *depths, const float *radii, int64_t *order, uint32_t *keys,
                          int64_t *buf) {
    int64_t m = 0;
    for (int64_t g = 0; g < n; ++g)
        if (radii[2 * g] > 0.0f && radii[2 * g + 1] > 0.0f) {
            keys[m] = float_key(depths[g]);
            order[m++] = g;
        }
    uint32_t *k_in = keys, *k_out = keys + m;
    int64_t *o_in = order, *o_out = buf;
    for (int shift = 0; shift < 32; shift += 8) {
        int64_t count[257] = {0};
        for (int64_t i = 0; i < m; ++i) count[((k_in[i] >> shift) & 0xFF) + 1] += 1;
        if (m == 0 || count[((k_in[0] >> shift) & 0xFF) + 1] == m) continue; /* one bucket: already in order */
        for (int b = 0; b < 256; ++b) count[b + 1] += count[b];
        for (int64_t i = 0; i < m; ++i) {
            const int64_t dst = count[(k_in[i] >> shift) & 0xFF]++;
            k_out[dst] = k_in[i];
            o_out[dst] = o_in[i];
        }
        uint32_t *kt = k_in;
        k_in = k_out, k_out = kt;
        int64_t *ot = o_in;
        o_in = o_out, o_out = ot;
    }
    if (o_in != order) memcpy(order, o_in, sizeof(int64_t) * (size_t)m);
    return m;
}

/*
 * Front-to-back order of the rendered Gaussians (radii > 0 on both axes) into order [n]: their
 * indices sorted by depth, ties by index, i.e. a stable sort (the result of raster.py's reference
 * `torch.argsort(depths[visible], stable=True)`). LSD radix sort on the depth bits, four 8-bit
 * passes, each skipped when all keys share that byte: linear time, no comparison sort.
 * Returns the number of rendered Gaussians (entries written), or -1 when out of memory.
 */
int64_t gs_depth_order(int64_t n, const float *depths, const float *radii, int64_t *order) {
    uint32_t *keys = (uint32_t *)malloc(sizeof(uint32_t) * 2 * (size_t)(n > 0 ? n : 1));
    int64_t *buf = (int64_t *)malloc(sizeof(int64_t) * (size_t)(n > 0 ? n : 1));
    if (!keys || !buf) {
        free(keys);
        free(buf);
        return -1;
    }
    const int64_t m = depth_sort(n, depths, radii, order, keys, buf);
    free(keys);
    free(buf);
    return m;
}

/*
 * Bin Gaussians into tiles. `order` [n] lists Gaussian indices front to back; a Gaussian with a
 * zero radius is culled.
 * Pass 1 (ids == NULL): fills tile_offsets [n_tiles + 1] (CSR offsets) and returns the number of
 * (tile, Gaussian) pairs. Pass 2 (ids != NULL, offsets from pass 1): writes ids [pairs].
 */
int64_t gs_bin(int64_t n, const float *means2d, const float *radii, const int64_t *order,
               int width, int height, int32_t *tile_offsets, int32_t *ids) {
    const int tiles_x = (width + TILE - 1) / TILE, tiles_y = (height + TILE - 1) / TILE;
    const int n_tiles = tiles_x * tiles_y;
    int64_t total = 0;
    if (ids == NULL) {
        memset(tile_offsets, 0, sizeof(int32_t) * (size_t)(n_tiles + 1));
        for (int64_t k = 0; k < n; ++k) {
            int64_t g = order[k];
            int tx0, tx1, ty0, ty1;
            if (!tile_range(means2d[2 * g], means2d[2 * g + 1], radii[2 * g], radii[2 * g + 1], width, height,
                            &tx0, &tx1, &ty0, &ty1))
                continue;
            for (int ty = ty0; ty <= ty1; ++ty)
                for (int tx = tx0; tx <= tx1; ++tx) tile_offsets[ty * tiles_x + tx + 1] += 1;
        }
        for (int t = 0; t < n_tiles; ++t) tile_offsets[t + 1] += tile_offsets[t];
        return tile_offsets[n_tiles];
    }
    int32_t *cursor = (int32_t *)malloc(sizeof(int32_t) * (size_t)n_tiles);
    if (!cursor) return -1;
    memcpy(cursor, tile_offsets, sizeof(int32_t) * (size_t)n_tiles);
    for (int64_t k = 0; k < n; ++k) {
        int64_t g = order[k];
        int tx0, tx1, ty0, ty1;
        if (!tile_range(means2d[2 * g], means2d[2 * g + 1], radii[2 * g], radii[2 * g + 1], width, height,
                        &tx0, &tx1, &ty0, &ty1))
            continue;
        for (int ty = ty0; ty <= ty1; ++ty)
            for (int tx = tx0; tx <= tx1; ++tx) ids[cursor[ty * tiles_x + tx]++] = (int32_t)g;
        total += (int64_t)(tx1 - tx0 + 1) * (ty1 - ty0 + 1);
    }
    free(cursor);
    return total;
}

/* Per-tile copy of the Gaussians it lists, structure-of-arrays for the inner pixel loop, with
 * each one's pixel bounding box (the pixels whose centre lies within mean ± radii, as in
 * tile_range): a row or lane group outside it has no contribution from that Gaussian. */
typedef struct {
    float *mx, *my, *a, *b, *c, *op, *cut, *col; /* col: [count, C] */
    int32_t *x0, *x1, *y0, *y1;
    /* the entries (ascending: front to back) whose box covers a pixel row of the tile's band r of
     * forward blocks are row_ids[row_start[r] .. row_start[r + 1]) */
    int32_t row_start[TILE + 1], *row_ids;
} TileCache;

/* alpha >= 1/255 needs power <= ln(255 o); the margin keeps this pre-test (which only saves the
 * expf) from ever rejecting a contribution that the exact test below would accept. */
#define CUT_MARGIN 1e-3f

/* Per-thread scratch kept across calls (the pool keeps its threads, so it is reused): allocating a
 * few MB afresh per call costs page faults that, measured, took longer than the arithmetic. */
enum { SCRATCH_CACHE, SCRATCH_BIN, N_SCRATCH };
static _Thread_local struct {
    void *p;
    size_t size;
} scratch_buf[N_SCRATCH];

static void *scratch(int slot, size_t bytes) {
    if (scratch_buf[slot].size < bytes) {
        free(scratch_buf[slot].p);
        bytes = (bytes + 63) / 64 * 64;
        scratch_buf[slot].p = aligned_alloc(64, bytes);
        scratch_buf[slot].size = scratch_buf[slot].p ? bytes : 0;
    }
    return scratch_buf[slot].p;
}

/*
 * gs_depth_order followed by both passes of gs_bin in one call, with the depth order and each
 * Gaussian's tile range computed once (the two-call path computes the ranges twice and goes
 * through Python between the steps); the same lists. Fills tile_offsets [n_tiles + 1] and, when
 * the (tile, Gaussian) pairs fit the capacity `cap`, ids [pairs]. Returns the number of pairs (when
 * it exceeds cap, ids is untouched: call again with a larger buffer), or -1 when out of memory.
 */
int64_t gs_tile_lists(int64_t n, const float *means2d, const float *radii, const float *depths, int width,
                      int height, int32_t *tile_offsets, int32_t *ids, int64_t cap) {
    const int tiles_x = (width + TILE - 1) / TILE, tiles_y = (height + TILE - 1) / TILE;
    const int n_tiles = tiles_x * tiles_y;
    const size_t nn = (size_t)(n > 0 ? n : 1);
    /* order [n] int64, sort scratch [n] int64 (reused for the ranges) and keys [2n] uint32 */
    char *mem = (char *)scratch(SCRATCH_BIN, nn * (2 * sizeof(int64_t) + 2 * sizeof(uint32_t)) + sizeof(int32_t) * (size_t)n_tiles);
    if (!mem) return -1;
    int64_t *order = (int64_t *)mem, *buf = order + nn;
    uint32_t *keys = (uint32_t *)(buf + nn);
    int32_t *cursor = (int32_t *)(keys + 2 * nn);
    const int64_t m = depth_sort(n, depths, radii, order, keys, buf);
    /* the tile ranges of the sorted Gaussians, packed as 4 x int16 (tiles_x, tiles_y < 2^15) into buf */
    int16_t(*range)[4] = (int16_t(*)[4])buf;
    if (tiles_x >= 32768 || tiles_y >= 32768) return -1;
    memset(tile_offsets, 0, sizeof(int32_t) * (size_t)(n_tiles + 1));
    for (int64_t k = 0; k < m; ++k) {
        const int64_t g = order[k];
        int tx0, tx1, ty0, ty1;
        if (!tile_range(means2d[2 * g], means2d[2 * g + 1], radii[2 * g], radii[2 * g + 1], width, height, &tx0,
                        &tx1, &ty0, &ty1)) {
            range[k][0] = -1;
            continue;
        }
        range[k][0] = (int16_t)tx0, range[k][1] = (int16_t)tx1, range[k][2] = (int16_t)ty0, range[k][3] = (int16_t)ty1;
        for (int ty = ty0; ty <= ty1; ++ty)
            for (int tx = tx0; tx <= tx1; ++tx) tile_offsets[ty * tiles_x + tx + 1] += 1;
    }
    for (int t = 0; t < n_tiles; ++t) tile_offsets[t + 1] += tile_offsets[t];
    const int64_t total = tile_offsets[n_tiles];
    if (total > cap || ids == NULL) return total;
    memcpy(cursor, tile_offsets, sizeof(int32_t) * (size_t)n_tiles);
    for (int64_t k = 0; k < m; ++k) {
        if (range[k][0] < 0) continue;
        const int32_t g = (int32_t)order[k];
        for (int ty = range[k][2]; ty <= range[k][3]; ++ty)
            for (int tx = range[k][0]; tx <= range[k][1]; ++tx) ids[cursor[ty * tiles_x + tx]++] = g;
    }
    return total;
}

static int cache_alloc(TileCache *tc, int count, int C) {
    size_t n = (size_t)(count > 0 ? count : 1);
    float *buf = (float *)scratch(SCRATCH_CACHE, sizeof(float) * n * (11 + TILE + (size_t)C));
    if (!buf) return 0;
    tc->mx = buf;
    tc->my = buf + n;
    tc->a = buf + 2 * n;
    tc->b = buf + 3 * n;
    tc->c = buf + 4 * n;
    tc->op = buf + 5 * n;
    tc->cut = buf + 6 * n;
    tc->col = buf + 7 * n;
    int32_t *ib = (int32_t *)(buf + (7 + (size_t)C) * n);
    tc->x0 = ib, tc->x1 = ib + n, tc->y0 = ib + 2 * n, tc->y1 = ib + 3 * n, tc->row_ids = ib + 4 * n;
    return 1;
}

static void cache_fill(TileCache *tc, const int32_t *ids, int count, int C, const float *means2d,
                       const float *radii, const float *conics, const float *opac, const float *colors) {
    const float lim = 1e7f; /* as tile_range: listed Gaussians have |mean| < lim */
    for (int k = 0; k < count; ++k) {
        int g = ids[k];
        const float mx = means2d[2 * g], my = means2d[2 * g + 1];
        const float rx = radii[2 * g] < lim ? radii[2 * g] : lim, ry = radii[2 * g + 1] < lim ? radii[2 * g + 1] : lim;
        tc->mx[k] = mx;
        tc->my[k] = my;
        tc->x0[k] = (int32_t)ceilf(mx - rx - 0.5f), tc->x1[k] = (int32_t)floorf(mx + rx - 0.5f);
        tc->y0[k] = (int32_t)ceilf(my - ry - 0.5f), tc->y1[k] = (int32_t)floorf(my + ry - 0.5f);
        tc->a[k] = conics[3 * g];
        tc->b[k] = conics[3 * g + 1];
        tc->c[k] = conics[3 * g + 2];
        tc->op[k] = opac[g];
        tc->cut[k] = opac[g] > ALPHA_MIN ? logf(opac[g] / ALPHA_MIN) + CUT_MARGIN : -1.0f;
        for (int ch = 0; ch < C; ++ch) tc->col[k * C + ch] = colors[(size_t)g * C + ch];
    }
}

/* The forward's lane blocks: BLOCK_W x BLOCK_H pixels (a square-ish block fits the small Gaussians
 * better than a row of LANES: fewer blocks meet each Gaussian). Every pixel's arithmetic is the
 * same in any block shape, so the image does not depend on it. */
#define BLOCK_W 4
#define BLOCK_H (LANES / BLOCK_W)
#define BANDS (TILE / BLOCK_H) /* rows of blocks per tile */

/* Fill the per-band entry lists of a tile whose first pixel row is ty: the entries whose box
 * covers a row of band r (rows ty + BLOCK_H r ..), front to back (a counting sort by band:
 * cheaper than scanning the whole tile list once per band). */
static void band_lists(TileCache *tc, int count, int ty) {
    int32_t *start = tc->row_start;
    memset(start, 0, sizeof(tc->row_start));
    for (int k = 0; k < count; ++k) {
        const int r0 = tc->y0[k] > ty ? tc->y0[k] - ty : 0, r1 = tc->y1[k] < ty + TILE - 1 ? tc->y1[k] - ty : TILE - 1;
        for (int b = r0 / BLOCK_H; b <= r1 / BLOCK_H; ++b) start[b + 1] += 1;
    }
    for (int b = 0; b < BANDS; ++b) start[b + 1] += start[b];
    int32_t cursor[BANDS];
    memcpy(cursor, start, sizeof(cursor));
    for (int k = 0; k < count; ++k) {
        const int r0 = tc->y0[k] > ty ? tc->y0[k] - ty : 0, r1 = tc->y1[k] < ty + TILE - 1 ? tc->y1[k] - ty : TILE - 1;
        for (int b = r0 / BLOCK_H; b <= r1 / BLOCK_H; ++b) tc->row_ids[cursor[b]++] = k;
    }
}

/* Whether entry k's box misses the lane group of pixels x0 .. x0 + LANES - 1. */
static inline int misses_lanes(const TileCache *tc, int k, int x0) {
    return tc->x1[k] < x0 || tc->x0[k] > x0 + LANES - 1;
}

/* Alpha min(ALPHA_MAX, o exp(-power)) of entry k; *G gets exp(-power), *clamped the lanes at ALPHA_MAX. */
static inline v8f gauss_alpha_of(const TileCache *tc, int k, v8f power, v8f *G, v8i *clamped) {
    *G = vexp(-power);
    const v8f raw = tc->op[k] * *G;
    *clamped = raw > ALPHA_MAX;
    return vsel(*clamped, vsplat(ALPHA_MAX), raw);
}

static inline v8f lane_offsets(void) { return (v8f){0.5f, 1.5f, 2.5f, 3.5f, 4.5f, 5.5f, 6.5f, 7.5f}; }

/* Composite the block of pixels (xb.., yb..) (lane l: column xb + l % BLOCK_W, row yb + l / BLOCK_W)
 * from the tile entries `band` [nr] covering its rows. */
static inline __attribute__((always_inline)) void forward_block(const TileCache *tc, const int32_t *band, int nr,
                                                               int count, int C, int xb, int yb, int width, int height,
                                                               float *out_img, float *out_T, int32_t *out_last) {
    const v8i col = {0, 1, 2, 3, 0, 1, 2, 3}, row = {0, 0, 0, 0, 1, 1, 1, 1};
    v8f px, py; /* pixel centres, as (float) x + 0.5f in the row form */
    for (int l = 0; l < LANES; ++l) px[l] = (float)(xb + col[l]) + 0.5f, py[l] = (float)(yb + row[l]) + 0.5f;
    const v8i inside = (col < vsplati(width - xb)) & (row < vsplati(height - yb));
    v8f T = vsplat(1.0f), acc[MAX_CHANNELS];
    for (int ch = 0; ch < C; ++ch) acc[ch] = vsplat(0.0f);
    v8i last = vsplati(count), done = ~inside;
    for (int j = 0; j < nr; ++j) {
        const int k = band[j];
        if (tc->x1[k] < xb || tc->x0[k] > xb + BLOCK_W - 1) continue; /* (the band's entries cover its rows) */
        const v8f dx = tc->mx[k] - px, dy = tc->my[k] - py;
        const v8f power = 0.5f * (tc->a[k] * dx * dx + tc->c[k] * dy * dy) + tc->b[k] * dx * dy;
        v8i m = ~done & (power <= tc->cut[k]);
        if (!vany(m)) continue;
        v8f G;
        v8i clamped;
        const v8f alpha = gauss_alpha_of(tc, k, power, &G, &clamped);
        m &= alpha >= ALPHA_MIN;
        if (!vany(m)) continue;
        const v8f next_T = T * (1.0f - alpha);
        const v8i stop = m & (next_T < T_MIN); /* these lanes stop before blending k */
        last = vseli(stop, vsplati(k), last);
        done |= stop;
        m &= ~stop;
        const v8f w = vsel(m, alpha * T, vsplat(0.0f));
        for (int ch = 0; ch < C; ++ch) acc[ch] += w * tc->col[k * C + ch];
        T = vsel(m, next_T, T);
        if (vall(done)) break;
    }
    for (int l = 0; l < LANES; ++l) {
        if (!inside[l]) continue;
        const size_t p = (size_t)(yb + row[l]) * width + xb + col[l];
        for (int ch = 0; ch < C; ++ch) out_img[p * C + ch] = acc[ch][l];
        out_T[p] = T[l];
        out_last[p] = last[l];
    }
}

/* The tiles in the order the threads claim them: most (tile, Gaussian) pairs first, so the
 * small tiles come last and even out the threads' finishing times. Returns NULL when out of memory. */
static int32_t *tile_schedule(const int32_t *tile_offsets, int n_tiles) {
    int32_t *order = (int32_t *)malloc(sizeof(int32_t) * (size_t)(n_tiles > 0 ? n_tiles : 1));
    if (!order) return NULL;
    for (int t = 0; t < n_tiles; ++t) { /* insertion sort, stable: the tiles are few */
        const int32_t w = tile_offsets[t + 1] - tile_offsets[t];
        int i = t;
        for (; i > 0 && tile_offsets[order[i - 1] + 1] - tile_offsets[order[i - 1]] < w; --i) order[i] = order[i - 1];
        order[i] = t;
    }
    return order;
}

/* One composite call: its arguments and the tiles in claiming order (items of gs_parallel_for). */
typedef struct {
    int C, width, height, tiles_x;
    const float *means2d, *radii, *conics, *opac, *colors;
    const int32_t *tile_offsets, *ids, *schedule;
    float *out_img, *out_T;
    int32_t *out_last;
    const float *fwd_T, *grad_img, *grad_alpha; /* backward: the forward's out_T and out_last, */
    const int32_t *fwd_last;                     /* the incoming gradients, */
    float *slots;                                /* the per-pair slots [pairs, 6 + C] (Fisher: FISHER_K(C)) */
    atomic_int failed;
    const float *bg;                             /* Fisher mode: the background [C], or NULL */
} CompositeJob;

/* The tile of work item `item` (the schedule's order: crowded tiles first): its first entry, its
 * entry count and its pixel origin, and its entries cached in tc. 0 when the cache cannot be
 * allocated (the job is then marked failed). */
static int open_tile(CompositeJob *job, int64_t item, TileCache *tc, int *start, int *count, int *x0, int *y0) {
    const int t = job->schedule[item];
    *start = job->tile_offsets[t], *count = job->tile_offsets[t + 1] - *start;
    *x0 = (t % job->tiles_x) * TILE, *y0 = (t / job->tiles_x) * TILE;
    if (!cache_alloc(tc, *count, job->C)) {
        atomic_store(&job->failed, 1);
        return 0;
    }
    cache_fill(tc, job->ids + *start, *count, job->C, job->means2d, job->radii, job->conics, job->opac, job->colors);
    return 1;
}

static void forward_tile(void *ctx, int64_t item) {
    CompositeJob *job = (CompositeJob *)ctx;
    const int C = job->C, width = job->width, height = job->height;
    int start, count, x0, y0;
    TileCache tc;
    if (!open_tile(job, item, &tc, &start, &count, &x0, &y0)) return;
    band_lists(&tc, count, y0);
    float *out_img = job->out_img, *out_T = job->out_T;
    int32_t *out_last = job->out_last;
    for (int yb = y0; yb < y0 + TILE && yb < height; yb += BLOCK_H) {
        const int b = (yb - y0) / BLOCK_H;
        const int32_t *band = tc.row_ids + tc.row_start[b], nr = tc.row_start[b + 1] - tc.row_start[b];
        for (int xb = x0; xb < x0 + TILE && xb < width; xb += BLOCK_W) {
            /* C = 3 (colour, as in training) and 4 (colour + depth) as constants: accumulators
             * in registers */
            if (C == 3)
                forward_block(&tc, band, nr, count, 3, xb, yb, width, height, out_img, out_T, out_last);
            else if (C == 4)
                forward_block(&tc, band, nr, count, 4, xb, yb, width, height, out_img, out_T, out_last);
            else
                forward_block(&tc, band, nr, count, C, xb, yb, width, height, out_img, out_T, out_last);
        }
    }
}

/*
 * Forward. radii [n, 2] as given to gs_bin; colors [n, C]; out_img [H, W, C] (no background), out_T [H, W] final transmittance,
 * out_last [H, W] (tile-list position just past the last Gaussian blended, i.e. the one at which
 * the pixel stopped, or the list length). Returns 0, or -1 if C is out of range / out of memory.
 */
int gs_forward(int64_t n, int C, const float *means2d, const float *radii, const float *conics,
               const float *opac, const float *colors, const int32_t *tile_offsets, const int32_t *ids,
               int width, int height, float *out_img, float *out_T, int32_t *out_last, int nthreads) {
    (void)n;
    if (C < 1 || C > MAX_CHANNELS) return -1;
    const int tiles_x = (width + TILE - 1) / TILE, tiles_y = (height + TILE - 1) / TILE;
    const int n_tiles = tiles_x * tiles_y;
    int32_t *schedule = tile_schedule(tile_offsets, n_tiles);
    if (!schedule) return -1;
    CompositeJob job = {C, width, height, tiles_x, means2d, radii, conics, opac, colors, tile_offsets, ids, schedule,
                        out_img, out_T, out_last, NULL, NULL, NULL, NULL, NULL, 0};
    gs_parallel_for(nthreads, n_tiles, forward_tile, &job);
    free(schedule);
    return atomic_load(&job.failed) ? -1 : 0;
}

#define GROUPS_X (TILE / LANES)  /* lane groups per tile row */
#define GROUPS (TILE * GROUPS_X) /* lane groups per tile */

/* The backward's walk state of a tile's lane groups (LANES pixels of one row each): the
 * transmittance T in front of the current entry (recovered by dividing each alpha out of T) and
 * the colour behind it, with the forward's results and the incoming gradients. */
typedef struct {
    v8f T[GROUPS], T_final[GROUPS], ga[GROUPS], gi[GROUPS * MAX_CHANNELS], behind[GROUPS * MAX_CHANNELS];
    v8i last[GROUPS];
    int kmax[GROUPS]; /* no lane of the group blended entries >= kmax */
} BackwardState;

/* One entry's visits of the lane groups its box covers that pass the power cut, in (row, x)
 * order: group, column slot (of the entry's dx terms), dy, power and the passing lanes. */
typedef struct {
    int n, G[GROUPS], col[GROUPS];
    float dy[GROUPS];
    v8f power[GROUPS];
    v8i m[GROUPS];
    /* per column slot: dx and its products with the conic */
    v8f dx[GROUPS_X], adx[GROUPS_X], bdx[GROUPS_X];
} EntryVisits;

/* The contribution of visit v of entry k (branch-free, so that two visits run side by side): the
 * lanes with a contribution, the group's walk state after the entry, and the gradient
 * contributions c (d/d mx, my, conic a, b, c, opacity, colours). Every value is the operation of
 * the per-pixel form on the same operands (the dx and dy factors computed once per entry). */
typedef struct {
    v8i m;
    v8f T, behind[MAX_CHANNELS], c[6 + MAX_CHANNELS];
} Visit;

/* The compositing values of visit v of entry k: alpha, exp(-power) Gf, the lanes clamped at
 * ALPHA_MAX and those with a contribution m, 1 / (1 - alpha), the transmittance T in front of the
 * entry and the blending weight w = alpha T (0 off m). */
typedef struct {
    v8f alpha, Gf, inv_one_minus, T, w;
    v8i m, clamped;
} VisitAlpha;

static inline __attribute__((always_inline)) void visit_alpha(const TileCache *tc, int k, const BackwardState *bs,
                                                             const EntryVisits *ev, int v, VisitAlpha *a) {
    const int G = ev->G[v];
    a->alpha = gauss_alpha_of(tc, k, ev->power[v], &a->Gf, &a->clamped);
    a->m = ev->m[v] & (a->alpha >= ALPHA_MIN);
    a->inv_one_minus = 1.0f / (1.0f - a->alpha); /* one division for the C + 2 uses */
    a->T = vsel(a->m, bs->T[G] * a->inv_one_minus, bs->T[G]);
    a->w = vsel(a->m, a->alpha * a->T, vsplat(0.0f));
}

static inline __attribute__((always_inline)) void visit_entry(const TileCache *tc, int k, int C, const BackwardState *bs,
                                                             const EntryVisits *ev, int v, Visit *out) {
    const int G = ev->G[v], i = ev->col[v];
    const float dy = ev->dy[v], b = tc->b[k], c = tc->c[k];
    VisitAlpha va;
    visit_alpha(tc, k, bs, ev, v, &va);
    const v8f alpha = va.alpha, Gf = va.Gf, inv_one_minus = va.inv_one_minus, T = va.T, w = va.w;
    const v8i m = va.m, clamped = va.clamped;
    out->m = m;
    out->T = T;
    v8f dalpha = bs->ga[G] * bs->T_final[G] * inv_one_minus;
    for (int ch = 0; ch < C; ++ch) {
        const float col = tc->col[k * C + ch];
        const v8f g = bs->gi[G * C + ch], bh = bs->behind[G * C + ch];
        out->c[6 + ch] = w * g;
        dalpha += g * (col * T - bh * inv_one_minus);
        out->behind[ch] = bh + w * col;
    }
    /* saturated alpha passes no gradient to opacity or shape */
    dalpha = vsel(m & ~clamped, dalpha, vsplat(0.0f));
    out->c[5] = dalpha * Gf;
    const v8f dpower = -dalpha * alpha, dx = ev->dx[i];
    out->c[0] = dpower * (ev->adx[i] + b * dy);
    out->c[1] = dpower * (ev->bdx[i] + c * dy);
    out->c[2] = dpower * 0.5f * dx * dx;
    out->c[3] = dpower * dx * dy;
    out->c[4] = dpower * 0.5f * dy * dy;
}

/* A visit with a contribution (alpha >= 1/255 on some lane) takes group G past entry k and adds
 * to the entry's lane-wise sums s; one without changes nothing, as if never made. Returns whether
 * it contributed. */
static inline __attribute__((always_inline)) int commit_visit(int C, BackwardState *bs, int G, const Visit *v, v8f *s) {
    if (!vany(v->m)) return 0;
    bs->T[G] = v->T;
    for (int ch = 0; ch < C; ++ch) bs->behind[G * C + ch] = v->behind[ch];
    for (int e = 0; e < 6 + C; ++e) s[e] += v->c[e];
    return 1;
}

static inline __attribute__((always_inline)) void backward_init(int C, int x0, int y0, int width, int rows,
                                                               int groups_x, const float *out_T,
                                                               const int32_t *out_last, const float *grad_img,
                                                               const float *grad_alpha, BackwardState *bs) {
    for (int r = 0; r < rows; ++r)
        for (int gx = 0; gx < groups_x; ++gx) {
            const int G = r * GROUPS_X + gx, xg = x0 + gx * LANES, y = y0 + r;
            bs->T_final[G] = vsplat(1.0f), bs->ga[G] = vsplat(0.0f), bs->last[G] = vsplati(0), bs->kmax[G] = 0;
            for (int ch = 0; ch < C; ++ch) bs->gi[G * C + ch] = bs->behind[G * C + ch] = vsplat(0.0f);
            for (int l = 0; l < LANES && xg + l < width; ++l) {
                const size_t p = (size_t)y * width + xg + l;
                bs->T_final[G][l] = out_T[p];
                if (grad_alpha) bs->ga[G][l] = grad_alpha[p];
                bs->last[G][l] = out_last[p];
                if (bs->last[G][l] > bs->kmax[G]) bs->kmax[G] = bs->last[G][l];
                if (grad_img)
                    for (int ch = 0; ch < C; ++ch) bs->gi[G * C + ch][l] = grad_img[p * C + ch];
            }
            bs->T[G] = bs->T_final[G];
        }
}

/* The visits of entry k (tile origin x0, y0; rows x groups_x lane groups) into ev: the columns of
 * lane groups its box covers, with their dx terms, then the visits passing the power cut
 * (power = 0.5 (a dx dx + c dy dy) + b dx dy, as in forward_block), in (row, x) order. */
static inline __attribute__((always_inline)) void list_visits(const TileCache *tc, int k, int x0, int y0, int rows,
                                                             int groups_x, const BackwardState *bs, EntryVisits *ev) {
    const float my = tc->my[k], a = tc->a[k], b = tc->b[k], c = tc->c[k], cut = tc->cut[k];
    int gxs[GROUPS_X], nc = 0;
    for (int gx = 0; gx < groups_x; ++gx) {
        const int xg = x0 + gx * LANES;
        if (misses_lanes(tc, k, xg)) continue;
        const v8f dx = tc->mx[k] - ((float)xg + lane_offsets());
        gxs[nc] = gx, ev->dx[nc] = dx, ev->adx[nc] = a * dx, ev->bdx[nc] = b * dx;
        ++nc;
    }
    const int r0 = tc->y0[k] > y0 ? tc->y0[k] - y0 : 0, r1 = tc->y1[k] - y0 < rows - 1 ? tc->y1[k] - y0 : rows - 1;
    ev->n = 0;
    for (int r = r0; r <= r1 && nc > 0; ++r) {
        const float dy = my - ((float)(y0 + r) + 0.5f), cdy2 = c * dy * dy;
        for (int i = 0; i < nc; ++i) {
            const int G = r * GROUPS_X + gxs[i];
            if (k >= bs->kmax[G]) continue;
            const v8f power = 0.5f * (ev->adx[i] * ev->dx[i] + cdy2) + ev->bdx[i] * dy; /* as the forward's */
            const v8i m = (vsplati(k) < bs->last[G]) & (power <= cut);
            if (!vany(m)) continue;
            ev->G[ev->n] = G, ev->col[ev->n] = i, ev->dy[ev->n] = dy, ev->power[ev->n] = power, ev->m[ev->n] = m;
            ev->n++;
        }
    }
}

/* ---------------------------------------------------------------------------------------------
 * Fisher mode: per Gaussian, the sums over pixels p and colour channels ch of the squared
 * derivatives of the rendered colour C_p,ch (FisherRF's diagonal Fisher approximation), in the
 * form that the per-Gaussian parameters' diagonals follow from exactly.
 *
 * At pixel p the derivative of C_p,ch w.r.t. entry k's screen-space values z = (mx, my, conic a, b,
 * c, opacity) is one term, dalpha_ch(p) * v(p), with v = (-alpha (a dx + b dy), -alpha (b dx + c dy),
 * -alpha dx^2 / 2, -alpha dx dy, -alpha dy^2 / 2, exp(-power)) the same for every channel (0 where
 * alpha is clamped at ALPHA_MAX, as the loss backward) and dalpha_ch = col_ch T - (behind_ch +
 * bg_ch T_final) / (1 - alpha); w.r.t. k's colour col_ch' it is w(p) = alpha T when ch' = ch, else
 * 0. A Gaussian parameter theta enters through z (projection) and col (appearance), both per
 * Gaussian, so dC_p,ch/dtheta = J_z(theta) . u + J_col,ch(theta) w with u = dalpha_ch v; its
 * square summed over p and ch is, exactly,
 *     J_z^T M J_z + 2 sum_ch J_z^T X_ch J_col,ch + S sum_ch J_col,ch^2,
 * M = sum_p (sum_ch dalpha_ch^2) v v^T (21 entries: the upper triangle, row-major),
 * X_ch = sum_p dalpha_ch w v (6 per channel), S = sum_p w^2.
 * The slots per pair hold these FISHER_K(C) = 22 + 6 C sums.
 * --------------------------------------------------------------------------------------------- */
#define FISHER_K(C) (22 + 6 * (C))
#define FISHER_KMAX FISHER_K(MAX_CHANNELS)

typedef struct {
    v8i m;
    v8f T, behind[MAX_CHANNELS], c[FISHER_KMAX];
} FisherVisit;

static inline __attribute__((always_inline)) void visit_fisher(const TileCache *tc, int k, int C, const float *bg,
                                                              const BackwardState *bs, const EntryVisits *ev, int v,
                                                              FisherVisit *out) {
    VisitAlpha a;
    visit_alpha(tc, k, bs, ev, v, &a);
    out->m = a.m, out->T = a.T;
    const int G = ev->G[v];
    const v8i shape = a.m & ~a.clamped; /* saturated alpha: no derivative w.r.t. opacity or shape */
    const v8f zero = vsplat(0.0f), na = -a.alpha, dx = ev->dx[ev->col[v]];
    const float dy = ev->dy[v];
    v8f vv[6];
    vv[0] = vsel(shape, na * (ev->adx[ev->col[v]] + tc->b[k] * dy), zero);
    vv[1] = vsel(shape, na * (ev->bdx[ev->col[v]] + tc->c[k] * dy), zero);
    vv[2] = vsel(shape, na * 0.5f * dx * dx, zero);
    vv[3] = vsel(shape, na * dx * dy, zero);
    vv[4] = vsel(shape, na * 0.5f * dy * dy, zero);
    vv[5] = vsel(shape, a.Gf, zero);
    v8f q = zero;
    for (int ch = 0; ch < C; ++ch) {
        const float col = tc->col[k * C + ch];
        const v8f bh = bs->behind[G * C + ch];
        v8f da = col * a.T - bh * a.inv_one_minus;
        if (bg) da -= bg[ch] * bs->T_final[G] * a.inv_one_minus;
        da = vsel(a.m, da, zero);
        q += da * da;
        const v8f dw = da * a.w;
        for (int e = 0; e < 6; ++e) out->c[21 + 6 * ch + e] = dw * vv[e];
        out->behind[ch] = bh + a.w * col;
    }
    int e = 0;
    for (int r = 0; r < 6; ++r) {
        const v8f qr = q * vv[r];
        for (int t = r; t < 6; ++t) out->c[e++] = qr * vv[t];
    }
    out->c[21 + 6 * C] = a.w * a.w;
}

static inline __attribute__((always_inline)) int commit_fisher(int C, BackwardState *bs, int G, const FisherVisit *v,
                                                              v8f *s) {
    if (!vany(v->m)) return 0;
    bs->T[G] = v->T;
    for (int ch = 0; ch < C; ++ch) bs->behind[G * C + ch] = v->behind[ch];
    for (int e = 0; e < FISHER_K(C); ++e) s[e] += v->c[e];
    return 1;
}

/*
 * The gradient slots tile_slots [count, 6 + C] of a tile's entries, entry by entry back to front.
 * Each entry visits the lane groups its box covers, in (row, x) order, and sums its contributions
 * lane-wise in registers, then across lanes; a group meets its entries back to front, as in a
 * per-pixel walk. The visits that pass the power cut are listed first and then made two at a time
 * (independent groups: twice the work in flight), each summed in its turn, so the sums are those
 * of one visit at a time. With `fisher` (a constant at each call) the slots are [count,
 * FISHER_K(C)] of the Fisher mode instead (grad_img and grad_alpha unused; bg [C] or NULL), one
 * visit at a time.
 */
static inline __attribute__((always_inline)) void backward_entries(const TileCache *tc, int count, int C, int x0,
                                                                  int y0, int width, int height, const float *out_T,
                                                                  const int32_t *out_last, const float *grad_img,
                                                                  const float *grad_alpha, const float *bg, int fisher,
                                                                  float *tile_slots) {
    const int K = fisher ? FISHER_K(C) : 6 + C;
    const int rows = height - y0 < TILE ? height - y0 : TILE;
    const int groups_x = ((width - x0 < TILE ? width - x0 : TILE) + LANES - 1) / LANES;
    BackwardState bs;
    EntryVisits ev;
    backward_init(C, x0, y0, width, rows, groups_x, out_T, out_last, grad_img, grad_alpha, &bs);
    for (int k = count - 1; k >= 0; --k) {
        float *slot = tile_slots + (size_t)k * K;
        list_visits(tc, k, x0, y0, rows, groups_x, &bs, &ev);
        v8f s[FISHER_KMAX]; /* lane-wise sums (the loss backward: the first 6 + C) */
        for (int e = 0; e < K; ++e) s[e] = vsplat(0.0f);
        int any = 0, v = 0;
        if (fisher) {
            for (; v < ev.n; ++v) {
                FisherVisit fv;
                visit_fisher(tc, k, C, bg, &bs, &ev, v, &fv);
                any |= commit_fisher(C, &bs, ev.G[v], &fv, s);
            }
        } else {
            for (; v + 1 < ev.n; v += 2) {
                Visit va, vb;
                visit_entry(tc, k, C, &bs, &ev, v, &va);
                visit_entry(tc, k, C, &bs, &ev, v + 1, &vb);
                any |= commit_visit(C, &bs, ev.G[v], &va, s);
                any |= commit_visit(C, &bs, ev.G[v + 1], &vb, s);
            }
            if (v < ev.n) {
                Visit va;
                visit_entry(tc, k, C, &bs, &ev, v, &va);
                any |= commit_visit(C, &bs, ev.G[v], &va, s);
            }
        }
        /* the lane sum of sums that stayed +0 is +0 */
        for (int e = 0; e < K; ++e) slot[e] = any ? vhsum(s[e]) : 0.0f;
    }
}

static void backward_tile(void *ctx, int64_t item) {
    CompositeJob *job = (CompositeJob *)ctx;
    const int C = job->C, K = 6 + C;
    int start, count, x0, y0;
    TileCache tc;
    if (!open_tile(job, item, &tc, &start, &count, &x0, &y0) || count == 0) return;
    float *tile_slots = job->slots + (size_t)start * K;
    if (C == 3) /* as in forward_tile */
        backward_entries(&tc, count, 3, x0, y0, job->width, job->height, job->fwd_T, job->fwd_last, job->grad_img,
                         job->grad_alpha, NULL, 0, tile_slots);
    else if (C == 4)
        backward_entries(&tc, count, 4, x0, y0, job->width, job->height, job->fwd_T, job->fwd_last, job->grad_img,
                         job->grad_alpha, NULL, 0, tile_slots);
    else
        backward_entries(&tc, count, C, x0, y0, job->width, job->height, job->fwd_T, job->fwd_last, job->grad_img,
                         job->grad_alpha, NULL, 0, tile_slots);
}

/* Runs tile_fn over the tiles of `job` (crowded tiles first) with per-pair slots [pairs, K]
 * allocated here: returns them (the caller frees them), or NULL when out of memory. */
static float *run_slots(CompositeJob *job, int n_tiles, int K, void (*tile_fn)(void *, int64_t), int nthreads) {
    const int64_t pairs = job->tile_offsets[n_tiles];
    float *slots = (float *)malloc(sizeof(float) * (size_t)(pairs > 0 ? pairs : 1) * K); /* all written */
    int32_t *schedule = tile_schedule(job->tile_offsets, n_tiles);
    if (!slots || !schedule) {
        free(slots);
        free(schedule);
        return NULL;
    }
    job->slots = slots, job->schedule = schedule;
    gs_parallel_for(nthreads, n_tiles, tile_fn, job);
    free(schedule);
    job->schedule = NULL;
    if (atomic_load(&job->failed)) {
        free(slots);
        return NULL;
    }
    return slots;
}

/*
 * Backward. grad_img [H, W, C] = dL/d out_img, grad_alpha [H, W] = dL/d (1 - out_T).
 * Outputs (overwritten): g_means2d [n, 2], g_conics [n, 3], g_opac [n], g_colors [n, C].
 * Each (tile, Gaussian) pair accumulates into its own slot, and the slots are summed per Gaussian
 * in list order afterwards, so the result does not depend on the number of threads or the schedule.
 */
int gs_backward(int64_t n, int C, const float *means2d, const float *radii, const float *conics,
                const float *opac, const float *colors, const int32_t *tile_offsets, const int32_t *ids, int width,
                int height, const float *out_T, const int32_t *out_last, const float *grad_img,
                const float *grad_alpha, float *g_means2d, float *g_conics, float *g_opac,
                float *g_colors, int nthreads) {
    if (C < 1 || C > MAX_CHANNELS) return -1;
    const int tiles_x = (width + TILE - 1) / TILE, tiles_y = (height + TILE - 1) / TILE;
    const int n_tiles = tiles_x * tiles_y;
    const int64_t pairs = tile_offsets[n_tiles];
    const int K = 6 + C; /* per pair: d/d mx, my, conic a, b, c, opacity, then colours */
    CompositeJob job = {C, width, height, tiles_x, means2d, radii, conics, opac, colors, tile_offsets, ids, NULL,
                        NULL, NULL, NULL, out_T, grad_img, grad_alpha, out_last, NULL, 0};
    float *slots = run_slots(&job, n_tiles, K, backward_tile, nthreads);
    if (!slots) return -1;
    memset(g_means2d, 0, sizeof(float) * (size_t)n * 2);
    memset(g_conics, 0, sizeof(float) * (size_t)n * 3);
    memset(g_opac, 0, sizeof(float) * (size_t)n);
    memset(g_colors, 0, sizeof(float) * (size_t)n * C);
    for (int64_t e = 0; e < pairs; ++e) {
        const int32_t g = ids[e];
        const float *s = slots + (size_t)e * K;
        g_means2d[2 * g] += s[0];
        g_means2d[2 * g + 1] += s[1];
        g_conics[3 * g] += s[2];
        g_conics[3 * g + 1] += s[3];
        g_conics[3 * g + 2] += s[4];
        g_opac[g] += s[5];
        for (int ch = 0; ch < C; ++ch) g_colors[(size_t)g * C + ch] += s[6 + ch];
    }
    free(slots);
    return 0;
}

static void fisher_tile(void *ctx, int64_t item) {
    CompositeJob *job = (CompositeJob *)ctx;
    const int C = job->C;
    int start, count, x0, y0;
    TileCache tc;
    if (!open_tile(job, item, &tc, &start, &count, &x0, &y0) || count == 0) return;
    float *tile_slots = job->slots + (size_t)start * FISHER_K(C);
    if (C == 3) /* the rendered colour: a constant channel count */
        backward_entries(&tc, count, 3, x0, y0, job->width, job->height, job->fwd_T, job->fwd_last, NULL, NULL, job->bg, 1,
                         tile_slots);
    else
        backward_entries(&tc, count, C, x0, y0, job->width, job->height, job->fwd_T, job->fwd_last, NULL, NULL, job->bg, 1,
                         tile_slots);
}

/*
 * Fisher backward (the Fisher mode of backward_entries): for one rendered view (gs_forward's out_T, out_last with
 * the same inputs) and background bg [C] (NULL: black), the per-Gaussian sums over pixels and
 * channels f_geo [n, 21] (M: the upper triangle of the 6 x 6 matrix over mx, my, conic a, b, c,
 * opacity, row-major), f_cross [n, 6 C] (X_ch, channel-major) and f_w2 [n] (S). Summed per Gaussian
 * in list order from per-pair slots, as gs_backward: independent of threads and schedule.
 * Returns 0, or -1 if C is out of range / out of memory.
 */
int gs_backward_fisher(int64_t n, int C, const float *means2d, const float *radii, const float *conics,
                       const float *opac, const float *colors, const int32_t *tile_offsets, const int32_t *ids,
                       int width, int height, const float *out_T, const int32_t *out_last, const float *bg,
                       float *f_geo, float *f_cross, float *f_w2, int nthreads) {
    if (C < 1 || C > MAX_CHANNELS) return -1;
    const int tiles_x = (width + TILE - 1) / TILE, tiles_y = (height + TILE - 1) / TILE;
    const int n_tiles = tiles_x * tiles_y;
    const int64_t pairs = tile_offsets[n_tiles];
    const int K = FISHER_K(C);
    CompositeJob job = {C, width, height, tiles_x, means2d, radii, conics, opac, colors, tile_offsets, ids, NULL,
                        NULL, NULL, NULL, out_T, NULL, NULL, out_last, NULL, 0, bg};
    float *slots = run_slots(&job, n_tiles, K, fisher_tile, nthreads);
    if (!slots) return -1;
    memset(f_geo, 0, sizeof(float) * (size_t)n * 21);
    memset(f_cross, 0, sizeof(float) * (size_t)n * 6 * C);
    memset(f_w2, 0, sizeof(float) * (size_t)n);
    for (int64_t e = 0; e < pairs; ++e) {
        const int32_t g = ids[e];
        const float *s = slots + (size_t)e * K;
        for (int j = 0; j < 21; ++j) f_geo[(size_t)g * 21 + j] += s[j];
        for (int j = 0; j < 6 * C; ++j) f_cross[(size_t)g * 6 * C + j] += s[21 + j];
        f_w2[g] += s[21 + 6 * C];
    }
    free(slots);
    return 0;
}

/* ------------------------------------------------------------------------------------------ */
/* EWA projection of 3D Gaussians (forward and backward), one Gaussian per loop iteration.      */
/* Same maths as raster.py's `project` (the PyTorch reference the tests compare against).      */

typedef struct {
    float R[9], t[3], fx, fy, cx, cy, lim_xn, lim_xp, lim_yn, lim_yp, near, eps2d;
} Camera;

static void quat_rot(const float *q, float *qn, float *Rq) {
    float n = sqrtf(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    if (n < 1e-12f) n = 1e-12f;
    const float w = q[0] / n, x = q[1] / n, y = q[2] / n, z = q[3] / n;
    qn[0] = w, qn[1] = x, qn[2] = y, qn[3] = z;
    Rq[0] = 1 - 2 * (y * y + z * z), Rq[1] = 2 * (x * y - w * z), Rq[2] = 2 * (x * z + w * y);
    Rq[3] = 2 * (x * y + w * z), Rq[4] = 1 - 2 * (x * x + z * z), Rq[5] = 2 * (y * z - w * x);
    Rq[6] = 2 * (x * z - w * y), Rq[7] = 2 * (y * z + w * x), Rq[8] = 1 - 2 * (x * x + y * y);
}

/* Shared forward pieces of Gaussian g: camera point p, 1/z, clamped tangents, rows j0, j1 of J W M. */
typedef struct {
    float p[3], inv_z, ux, uy, clamp_x, clamp_y, qn[4], Rq[9], WM[9], j0[3], j1[3];
    int in_front;
} ProjState;

static void proj_state(const Camera *cam, const float *m, const float *q, const float *s, ProjState *st) {
    const float *R = cam->R;
    for (int i = 0; i < 3; ++i) st->p[i] = R[3 * i] * m[0] + R[3 * i + 1] * m[1] + R[3 * i + 2] * m[2] + cam->t[i];
    st->in_front = st->p[2] > cam->near;
    st->inv_z = st->in_front ? 1.0f / st->p[2] : 1.0f;
    const float rx = st->p[0] * st->inv_z, ry = st->p[1] * st->inv_z;
    st->ux = rx < -cam->lim_xn ? -cam->lim_xn : (rx > cam->lim_xp ? cam->lim_xp : rx);
    st->uy = ry < -cam->lim_yn ? -cam->lim_yn : (ry > cam->lim_yp ? cam->lim_yp : ry);
    st->clamp_x = st->ux != rx;
    st->clamp_y = st->uy != ry;
    quat_rot(q, st->qn, st->Rq);
    /* WM[axis, j] = sum_k R[axis, k] Rq[k, j] s_j */
    for (int a = 0; a < 3; ++a)
        for (int j = 0; j < 3; ++j)
            st->WM[3 * a + j] = (R[3 * a] * st->Rq[j] + R[3 * a + 1] * st->Rq[3 + j] + R[3 * a + 2] * st->Rq[6 + j]) * s[j];
    for (int j = 0; j < 3; ++j) {
        st->j0[j] = cam->fx * st->inv_z * (st->WM[j] - st->ux * st->WM[6 + j]);
        st->j1[j] = cam->fy * st->inv_z * (st->WM[3 + j] - st->uy * st->WM[6 + j]);
    }
}

/* cam: [R(9), t(3), fx, fy, cx, cy, lim_xn, lim_xp, lim_yn, lim_yp, near, eps2d] (22 floats).
 * Outputs: means2d [n,2], conics [n,3], depths [n], radii [n,2] (0 where culled). */
int gs_project_state_floats(void) { return (int)(sizeof(ProjState) / sizeof(float)); }

/* state: NULL, or [n, gs_project_state_floats()] floats that receive each Gaussian's ProjState for
 * gs_project_backward (which otherwise recomputes it). */
#define PROJECT_CHUNK 256 /* Gaussians per work item */

/* One projection call's arguments (forward and backward), for its work items. */
typedef struct {
    Camera cam;
    const float *means, *quats, *scales, *opac;
    float *means2d, *conics, *depths, *radii, *state;                 /* forward */
    const float *g_means2d, *g_conics, *g_depths;                     /* backward */
    float *g_means, *g_quats, *g_scales;
} ProjectJob;

static void project_forward_range(void *ctx, int64_t begin, int64_t end) {
    const ProjectJob *job = (const ProjectJob *)ctx;
    const Camera cam = job->cam;
    const float *means = job->means, *quats = job->quats, *scales = job->scales, *opac = job->opac;
    float *means2d = job->means2d, *conics = job->conics, *depths = job->depths, *radii = job->radii, *state = job->state;
    for (int64_t g = begin; g < end; ++g) {
        ProjState st;
        proj_state(&cam, means + 3 * g, quats + 4 * g, scales + 3 * g, &st);
        if (state) memcpy((ProjState *)state + g, &st, sizeof st);
        const float a = st.j0[0] * st.j0[0] + st.j0[1] * st.j0[1] + st.j0[2] * st.j0[2] + cam.eps2d;
        const float b = st.j0[0] * st.j1[0] + st.j0[1] * st.j1[1] + st.j0[2] * st.j1[2];
        const float c = st.j1[0] * st.j1[0] + st.j1[1] * st.j1[1] + st.j1[2] * st.j1[2] + cam.eps2d;
        float det = a * c - b * b;
        if (det < 1e-12f) det = 1e-12f;
        conics[3 * g] = c / det, conics[3 * g + 1] = -b / det, conics[3 * g + 2] = a / det;
        means2d[2 * g] = cam.fx * st.p[0] * st.inv_z + cam.cx;
        means2d[2 * g + 1] = cam.fy * st.p[1] * st.inv_z + cam.cy;
        depths[g] = st.p[2];
        const float o = opac[g] > 1e-12f ? opac[g] : 1e-12f;
        const float level = logf(o / ALPHA_MIN);
        float rx = 0.0f, ry = 0.0f;
        if (st.in_front && level > 0.0f) {
            /* alpha >= 1/255 iff power <= ln(255 o): x half-extent sqrt(2 ln(255 o) Σxx); 0.1 % +
             * 0.01 px margin so rounding never culls a pixel the reference would blend */
            rx = sqrtf(2.0f * level * a) * 1.001f + 0.01f;
            ry = sqrtf(2.0f * level * c) * 1.001f + 0.01f;
            if (!isfinite(rx) || !isfinite(ry)) rx = ry = 0.0f;
        }
        radii[2 * g] = rx, radii[2 * g + 1] = ry;
    }
}

void gs_project_forward(int64_t n, const float *cam_params, const float *means, const float *quats,
                        const float *scales, const float *opac, float *means2d, float *conics,
                        float *depths, float *radii, float *state, int nthreads) {
    ProjectJob job = {.means = means, .quats = quats, .scales = scales, .opac = opac, .means2d = means2d,
                      .conics = conics, .depths = depths, .radii = radii, .state = state};
    memcpy(&job.cam, cam_params, sizeof(Camera));
    gs_parallel_range(nthreads, n, PROJECT_CHUNK, project_forward_range, &job);
}

/* Gradients w.r.t. means [n,3], quats [n,4], scales [n,3] from those w.r.t. the outputs. state: the
 * forward's (gs_project_forward with the same inputs), or NULL to recompute it here. */
static void project_backward_range(void *ctx, int64_t begin, int64_t end) {
    const ProjectJob *job = (const ProjectJob *)ctx;
    const Camera cam = job->cam;
    const float *R = cam.R;
    const float *means = job->means, *quats = job->quats, *scales = job->scales, *state = job->state;
    const float *g_means2d = job->g_means2d, *g_conics = job->g_conics, *g_depths = job->g_depths;
    float *g_means = job->g_means, *g_quats = job->g_quats, *g_scales = job->g_scales;
    for (int64_t g = begin; g < end; ++g) {
        ProjState st;
        const float *s = scales + 3 * g, *q = quats + 4 * g;
        if (state)
            memcpy(&st, (const ProjState *)state + g, sizeof st);
        else
            proj_state(&cam, means + 3 * g, q, s, &st);
        const float *j0 = st.j0, *j1 = st.j1;
        const float a = j0[0] * j0[0] + j0[1] * j0[1] + j0[2] * j0[2] + cam.eps2d;
        const float b = j0[0] * j1[0] + j0[1] * j1[1] + j0[2] * j1[2];
        const float c = j1[0] * j1[0] + j1[1] * j1[1] + j1[2] * j1[2] + cam.eps2d;
        const float det_raw = a * c - b * b;
        const float det = det_raw < 1e-12f ? 1e-12f : det_raw;
        /* conic = (c, -b, a) / det */
        const float gA = g_conics[3 * g], gB = g_conics[3 * g + 1], gC = g_conics[3 * g + 2];
        const float A = c / det, B = -b / det, C = a / det;
        float ga = gC / det, gb = -gB / det, gc = gA / det;
        if (det_raw >= 1e-12f) {
            const float gdet = -(gA * A + gB * B + gC * C) / det;
            ga += gdet * c, gc += gdet * a, gb += gdet * (-2.0f * b);
        }
        /* a = j0.j0, b = j0.j1, c = j1.j1 */
        float dj0[3], dj1[3];
        for (int j = 0; j < 3; ++j) {
            dj0[j] = 2.0f * ga * j0[j] + gb * j1[j];
            dj1[j] = 2.0f * gc * j1[j] + gb * j0[j];
        }
        /* j0 = fx inv_z (WM0 - ux WM2), j1 = fy inv_z (WM1 - uy WM2) */
        float dWM[9], d_inv_z = 0.0f, dux = 0.0f, duy = 0.0f;
        for (int j = 0; j < 3; ++j) {
            const float *WM = st.WM;
            dWM[j] = cam.fx * st.inv_z * dj0[j];
            dWM[3 + j] = cam.fy * st.inv_z * dj1[j];
            dWM[6 + j] = -cam.fx * st.inv_z * st.ux * dj0[j] - cam.fy * st.inv_z * st.uy * dj1[j];
            d_inv_z += cam.fx * (WM[j] - st.ux * WM[6 + j]) * dj0[j] + cam.fy * (WM[3 + j] - st.uy * WM[6 + j]) * dj1[j];
            dux += -cam.fx * st.inv_z * WM[6 + j] * dj0[j];
            duy += -cam.fy * st.inv_z * WM[6 + j] * dj1[j];
        }
        /* WM[a, j] = sum_k R[a, k] Rq[k, j] s_j */
        float dRq[9];
        for (int k = 0; k < 3; ++k)
            for (int j = 0; j < 3; ++j) {
                const float dM = R[k] * dWM[j] + R[3 + k] * dWM[3 + j] + R[6 + k] * dWM[6 + j];
                dRq[3 * k + j] = dM * s[j];
            }
        for (int j = 0; j < 3; ++j) {
            float acc = 0.0f;
            for (int k = 0; k < 3; ++k)
                acc += (R[k] * dWM[j] + R[3 + k] * dWM[3 + j] + R[6 + k] * dWM[6 + j]) * st.Rq[3 * k + j];
            g_scales[3 * g + j] = acc;
        }
        /* rotation of the unit quaternion (w, x, y, z), then the normalisation */
        const float w = st.qn[0], x = st.qn[1], y = st.qn[2], z = st.qn[3];
        const float *G = dRq;
        float dq[4];
        dq[0] = 2 * (-z * G[1] + y * G[2] + z * G[3] - x * G[5] - y * G[6] + x * G[7]);
        dq[1] = 2 * (y * G[1] + z * G[2] + y * G[3] - 2 * x * G[4] - w * G[5] + z * G[6] + w * G[7] - 2 * x * G[8]);
        dq[2] = 2 * (-2 * y * G[0] + x * G[1] + w * G[2] + x * G[3] + z * G[5] - w * G[6] + z * G[7] - 2 * y * G[8]);
        dq[3] = 2 * (-2 * z * G[0] - w * G[1] + x * G[2] + w * G[3] - 2 * z * G[4] + y * G[5] + x * G[6] + y * G[7]);
        float qnorm = sqrtf(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
        const int norm_clamped = qnorm < 1e-12f;
        if (norm_clamped) qnorm = 1e-12f;
        const float dot = dq[0] * w + dq[1] * x + dq[2] * y + dq[3] * z;
        for (int i = 0; i < 4; ++i) g_quats[4 * g + i] = (norm_clamped ? dq[i] : dq[i] - st.qn[i] * dot) / qnorm;
        /* means2d = (fx p.x inv_z + cx, fy p.y inv_z + cy); ux = clamp(p.x inv_z); depth = p.z */
        float dp[3] = {0.0f, 0.0f, 0.0f};
        const float gmx = g_means2d[2 * g], gmy = g_means2d[2 * g + 1];
        dp[0] += cam.fx * st.inv_z * gmx;
        dp[1] += cam.fy * st.inv_z * gmy;
        d_inv_z += cam.fx * st.p[0] * gmx + cam.fy * st.p[1] * gmy;
        if (!st.clamp_x) dp[0] += st.inv_z * dux, d_inv_z += st.p[0] * dux;
        if (!st.clamp_y) dp[1] += st.inv_z * duy, d_inv_z += st.p[1] * duy;
        if (st.in_front) dp[2] += -st.inv_z * st.inv_z * d_inv_z;
        dp[2] += g_depths[g];
        for (int i = 0; i < 3; ++i) g_means[3 * g + i] = R[i] * dp[0] + R[3 + i] * dp[1] + R[6 + i] * dp[2];
    }
}

void gs_project_backward(int64_t n, const float *cam_params, const float *means, const float *quats,
                         const float *scales, const float *state, const float *g_means2d, const float *g_conics,
                         const float *g_depths, float *g_means, float *g_quats, float *g_scales,
                         int nthreads) {
    ProjectJob job = {.means = means, .quats = quats, .scales = scales, .state = (float *)state,
                      .g_means2d = g_means2d, .g_conics = g_conics, .g_depths = g_depths, .g_means = g_means,
                      .g_quats = g_quats, .g_scales = g_scales};
    memcpy(&job.cam, cam_params, sizeof(Camera));
    gs_parallel_range(nthreads, n, PROJECT_CHUNK, project_backward_range, &job);
}
