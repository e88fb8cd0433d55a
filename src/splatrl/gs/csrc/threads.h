/* Shared by the C kernels of splatrl.gs (defined in raster.c). */
#ifndef SPLATRL_GS_THREADS_H
#define SPLATRL_GS_THREADS_H

/* Threads for one parallel region: nthreads, or OpenMP's default when it is 0 (1 without OpenMP).
 * Used in num_threads clauses instead of omp_set_num_threads, which would change torch's count. */
int gs_region_threads(int nthreads);

#endif
