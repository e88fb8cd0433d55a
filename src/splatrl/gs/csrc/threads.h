/* The threads of the C kernels of splatrl.gs (threads.c): a small pool with dynamic work sharing. */
#ifndef SPLATRL_GS_THREADS_H
#define SPLATRL_GS_THREADS_H

#include <stdint.h>

/* Threads for one parallel call: nthreads, or the CPUs this process may run on when it is 0. */
int gs_region_threads(int nthreads);

/* One work item: fn(ctx, item) for item in [0, n_items) of a gs_parallel_for. */
typedef void (*gs_item_fn)(void *ctx, int64_t item);

/*
 * Runs fn(ctx, i) for every i in [0, n_items) on up to nthreads threads (gs_region_threads), the
 * calling thread among them, and returns when all have finished. Items are claimed one at a time,
 * in ascending order, from one shared counter: a thread that is descheduled (another process
 * needs its core) simply claims fewer, and the caller never waits for a worker that has not
 * started an item. Idle workers spin briefly, then block (no busy barrier). Every item must do the
 * same arithmetic whichever thread runs it and write only its own outputs; then the results do
 * not depend on the number of threads or the schedule. Calls from several threads at once, or
 * from inside an item, run their items serially on the calling thread.
 */
void gs_parallel_for(int nthreads, int64_t n_items, gs_item_fn fn, void *ctx);

/* fn(ctx, begin, end) over [0, n) in chunks of `chunk` elements, as the items of a gs_parallel_for. */
typedef void (*gs_range_fn)(void *ctx, int64_t begin, int64_t end);
void gs_parallel_range(int nthreads, int64_t n, int64_t chunk, gs_range_fn fn, void *ctx);

#endif
