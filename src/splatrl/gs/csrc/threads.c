/*
 * The threads of the C kernels (threads.h): a pool of workers that share each parallel call's
 * items dynamically through one atomic counter, so that the call degrades gracefully when another
 * process takes a core. OpenMP's parallel regions partition statically or end in a barrier that
 * waits for every thread of the team, so one descheduled thread held the whole call for a
 * scheduler time slice (a 5k-Gaussian forward + backward took 4x its quiet time beside one busy
 * process). Here the calling thread claims items itself and waits only for items that another
 * thread has actually started.
 *
 * The counter holds the job's generation in its high 32 bits and the next item in its low 32
 * bits; a worker claims with a compare-and-swap on both, so a worker that wakes up late, after its
 * job has finished, can never claim an item of a later job. Idle workers poll for the next job for
 * a short while (SPIN_NS, yielding their core now and then), then block on a condition variable.
 */
#define _GNU_SOURCE
#include <pthread.h>
#include <sched.h>
#include <signal.h>
#include <stdatomic.h>
#include <time.h>
#include <unistd.h>

#include "threads.h"

#define MAX_WORKERS 255
#define SPIN_NS 100000L      /* an idle worker polls this long for the next job before blocking */
#define WAIT_SPIN_NS 20000L  /* the caller polls this long for the other threads' last items */
#define YIELD_NS 10000L      /* ... yielding the core this often while it polls */

static struct {
    pthread_mutex_t lock;
    pthread_cond_t wake;     /* workers block here between jobs */
    pthread_cond_t finished; /* the caller blocks here for the job's last items */
    int started, sleeping, seats, caller_waits; /* workers created / blocked / that may join the job */
    /* the current job: written under the lock, read under the lock by a joining worker */
    gs_item_fn fn;
    void *ctx;
    int64_t n_items;
    _Atomic uint32_t gen;   /* generation of the latest job */
    _Atomic uint64_t claim; /* gen << 32 | next item of the current job */
    _Atomic int64_t done;   /* items of the current job finished */
    atomic_flag in_use;     /* a caller is running a job */
} pool = {PTHREAD_MUTEX_INITIALIZER, PTHREAD_COND_INITIALIZER, PTHREAD_COND_INITIALIZER, .in_use = ATOMIC_FLAG_INIT};

int gs_region_threads(int nthreads) {
    if (nthreads > 0) return nthreads;
#ifdef __linux__
    cpu_set_t set;
    if (sched_getaffinity(0, sizeof set, &set) == 0 && CPU_COUNT(&set) > 0) return CPU_COUNT(&set);
#endif
    const long n = sysconf(_SC_NPROCESSORS_ONLN);
    return n > 0 ? (int)n : 1;
}

int gs_num_threads(void) { return gs_region_threads(0); }

static int64_t now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000L + ts.tv_nsec;
}

static inline void cpu_relax(void) {
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#endif
}

/* Polls until cond(arg) holds or ns nanoseconds have passed, yielding every YIELD_NS; returns cond. */
static int poll_for(int (*cond)(const void *), const void *arg, long ns) {
    const int64_t t0 = now_ns();
    int64_t last_yield = t0;
    for (;;) {
        for (int i = 0; i < 64; ++i) {
            if (cond(arg)) return 1;
            cpu_relax();
        }
        const int64_t t = now_ns();
        if (t - t0 >= ns) return cond(arg);
        if (t - last_yield >= YIELD_NS) {
            sched_yield();
            last_yield = t;
        }
    }
}

/* Claims the next item of job `gen`; 0 when the job has none left (or is no longer current). */
static int claim(uint32_t gen, int64_t n, int64_t *item) {
    uint64_t cur = atomic_load_explicit(&pool.claim, memory_order_relaxed);
    for (;;) {
        if ((uint32_t)(cur >> 32) != gen || (int64_t)(uint32_t)cur >= n) return 0;
        if (atomic_compare_exchange_weak_explicit(&pool.claim, &cur, cur + 1, memory_order_acquire,
                                                  memory_order_relaxed)) {
            *item = (int64_t)(uint32_t)cur;
            return 1;
        }
    }
}

static void run_items(uint32_t gen, gs_item_fn fn, void *ctx, int64_t n) {
    int64_t item;
    while (claim(gen, n, &item)) {
        fn(ctx, item);
        if (atomic_fetch_add_explicit(&pool.done, 1, memory_order_acq_rel) + 1 == n) {
            pthread_mutex_lock(&pool.lock);
            if (pool.caller_waits) pthread_cond_signal(&pool.finished);
            pthread_mutex_unlock(&pool.lock);
        }
    }
}

static int new_job(const void *seen) { return atomic_load_explicit(&pool.gen, memory_order_relaxed) != *(const uint32_t *)seen; }

static void *worker(void *arg) {
    uint32_t seen = (uint32_t)(uintptr_t)arg; /* the generation current when it was created */
    for (;;) {
        poll_for(new_job, &seen, SPIN_NS);
        pthread_mutex_lock(&pool.lock);
        while (!new_job(&seen)) {
            pool.sleeping++;
            pthread_cond_wait(&pool.wake, &pool.lock);
            pool.sleeping--;
        }
        const uint32_t gen = atomic_load_explicit(&pool.gen, memory_order_relaxed);
        const int join = pool.seats > 0;
        pool.seats -= join;
        const gs_item_fn fn = pool.fn;
        void *const ctx = pool.ctx;
        const int64_t n = pool.n_items;
        pthread_mutex_unlock(&pool.lock);
        seen = gen;
        if (join) run_items(gen, fn, ctx, n);
    }
    return NULL;
}

/* In a child process the workers are gone: start afresh. */
static void after_fork_child(void) {
    pthread_mutex_init(&pool.lock, NULL);
    pthread_cond_init(&pool.wake, NULL);
    pthread_cond_init(&pool.finished, NULL);
    pool.started = pool.sleeping = pool.seats = pool.caller_waits = 0;
    atomic_flag_clear(&pool.in_use);
}

static void register_fork_handler(void) { pthread_atfork(NULL, NULL, after_fork_child); }

/* Starts workers up to `want` (call with the lock held); fewer if the system refuses threads. */
static void start_workers(int want) {
    static pthread_once_t once = PTHREAD_ONCE_INIT;
    pthread_once(&once, register_fork_handler);
    if (want > MAX_WORKERS) want = MAX_WORKERS;
    sigset_t all, old;
    sigfillset(&all);
    pthread_sigmask(SIG_SETMASK, &all, &old); /* signals stay with the application's threads */
    pthread_attr_t attr;
    pthread_attr_init(&attr);
    pthread_attr_setdetachstate(&attr, PTHREAD_CREATE_DETACHED);
    while (pool.started < want) {
        pthread_t t;
        const uint32_t gen = atomic_load_explicit(&pool.gen, memory_order_relaxed);
        if (pthread_create(&t, &attr, worker, (void *)(uintptr_t)gen) != 0) break;
        pool.started++;
    }
    pthread_attr_destroy(&attr);
    pthread_sigmask(SIG_SETMASK, &old, NULL);
}

static int job_done(const void *n) { return atomic_load_explicit(&pool.done, memory_order_acquire) >= *(const int64_t *)n; }

void gs_parallel_for(int nthreads, int64_t n_items, gs_item_fn fn, void *ctx) {
    int nth = gs_region_threads(nthreads);
    if (nth > n_items) nth = (int)n_items;
    if (nth <= 1 || n_items >= (int64_t)UINT32_MAX || atomic_flag_test_and_set(&pool.in_use)) {
        for (int64_t i = 0; i < n_items; ++i) fn(ctx, i);
        return;
    }
    pthread_mutex_lock(&pool.lock);
    if (pool.started < nth - 1) start_workers(nth - 1);
    const uint32_t gen = atomic_load_explicit(&pool.gen, memory_order_relaxed) + 1;
    pool.fn = fn, pool.ctx = ctx, pool.n_items = n_items;
    pool.seats = nth - 1;
    atomic_store_explicit(&pool.done, 0, memory_order_relaxed);
    atomic_store_explicit(&pool.claim, (uint64_t)gen << 32, memory_order_release);
    atomic_store_explicit(&pool.gen, gen, memory_order_release);
    for (int k = 0; k < pool.seats && k < pool.sleeping; ++k) pthread_cond_signal(&pool.wake);
    pthread_mutex_unlock(&pool.lock);
    run_items(gen, fn, ctx, n_items);
    if (!poll_for(job_done, &n_items, WAIT_SPIN_NS)) {
        pthread_mutex_lock(&pool.lock);
        pool.caller_waits = 1;
        while (!job_done(&n_items)) pthread_cond_wait(&pool.finished, &pool.lock);
        pool.caller_waits = 0;
        pthread_mutex_unlock(&pool.lock);
    }
    atomic_flag_clear(&pool.in_use);
}

typedef struct {
    gs_range_fn fn;
    void *ctx;
    int64_t n, chunk;
} RangeJob;

static void range_item(void *ctx, int64_t item) {
    const RangeJob *job = (const RangeJob *)ctx;
    const int64_t begin = item * job->chunk, end = begin + job->chunk < job->n ? begin + job->chunk : job->n;
    job->fn(job->ctx, begin, end);
}

void gs_parallel_range(int nthreads, int64_t n, int64_t chunk, gs_range_fn fn, void *ctx) {
    if (n <= 0) return;
    if (chunk < 1) chunk = 1;
    RangeJob job = {fn, ctx, n, chunk};
    gs_parallel_for(nthreads, (n + chunk - 1) / chunk, range_item, &job);
}
