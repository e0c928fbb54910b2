/* A parallel for over the items of a batch for the kernels in this folder: fn(ctx, item, scratch) for every
 * item in [0, n), on `threads` threads (the calling one included), each with its own scratch of
 * `scratch_floats` floats; the threads take items in turn. Returns 0, or 1 when scratch could not be had. */
#ifndef SESC_PARALLEL_H
#define SESC_PARALLEL_H

#include <pthread.h>
#include <stdint.h>
#include <stdlib.h>

typedef void (*item_fn)(const void *ctx, int64_t item, float *scratch);

typedef struct {
    item_fn fn;
    const void *ctx;
    int64_t n, next;
    size_t scratch_floats;
    int failed;
} pool_t;

static void *pool_worker(void *arg) {
    pool_t *pool = (pool_t *)arg;
    float *scratch = (float *)malloc(sizeof(float) * (pool->scratch_floats ? pool->scratch_floats : 1));
    if (!scratch) {
        __atomic_store_n(&pool->failed, 1, __ATOMIC_RELAXED);
        return NULL;
    }
    for (;;) {
        int64_t item = __atomic_fetch_add(&pool->next, 1, __ATOMIC_RELAXED);
        if (item >= pool->n) break;
        pool->fn(pool->ctx, item, scratch);
    }
    free(scratch);
    return NULL;
}

static int parallel_for(item_fn fn, const void *ctx, int64_t n, size_t scratch_floats, int threads) {
    pool_t pool = {fn, ctx, n, 0, scratch_floats, 0};
    if (threads < 1) threads = 1;
    if (threads > n) threads = n > 0 ? (int)n : 1;
    pthread_t ids[threads > 1 ? threads - 1 : 1];
    int started = 0;
    for (int t = 0; t < threads - 1; t++) {
        if (pthread_create(&ids[t], NULL, pool_worker, &pool) != 0) break;
        started++;
    }
    pool_worker(&pool);
    for (int t = 0; t < started; t++) pthread_join(ids[t], NULL);
    return pool.failed;
}

#endif
